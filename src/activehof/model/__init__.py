"""activehof.model."""
