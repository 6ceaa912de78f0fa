"""Objects: mesh import and normalisation, and procedural object classes."""

from activehof.objects.mesh import MeshError, load_mesh, normalize_mesh, sample_surface

__all__ = ["MeshError", "load_mesh", "normalize_mesh", "sample_surface"]
