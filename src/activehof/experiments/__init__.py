"""activehof.experiments."""
