"""activehof.viz."""
