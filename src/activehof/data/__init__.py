"""activehof.data."""
