"""activehof.planning."""
