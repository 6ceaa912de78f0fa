"""activehof.objects.procedural."""
