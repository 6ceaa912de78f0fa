"""activehof.robot."""
