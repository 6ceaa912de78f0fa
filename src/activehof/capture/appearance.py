"""Surface colour of a mesh at ray hits: texture lookup, vertex colours or a flat material colour.

Prepared once per mesh (:class:`SurfaceColors`) so that each image only does array lookups.
"""

from __future__ import annotations

import numpy as np
import trimesh

DEFAULT_COLOR = np.array([0.7, 0.7, 0.7])


class SurfaceColors:
    """sRGB colours in [0, 1] for points given as (face, barycentric)."""

    def __init__(self, mesh: trimesh.Trimesh):
        visual = mesh.visual
        self._texture: np.ndarray | None = None
        self._face_uv: np.ndarray | None = None
        self._face_colors: np.ndarray | None = None  # (F, 3, 3): colour per face corner
        self._flat = DEFAULT_COLOR
        faces = np.asarray(mesh.faces)
        if isinstance(visual, trimesh.visual.TextureVisuals):
            material = visual.material
            image = getattr(material, "image", None)
            if image is None:
                image = getattr(material, "baseColorTexture", None)
            uv = visual.uv
            if image is not None and uv is not None and len(uv) == len(mesh.vertices):
                self._texture = np.asarray(image.convert("RGB"), dtype=np.float32) / 255.0
                self._face_uv = np.asarray(uv, dtype=np.float64)[faces]
                tint = _material_color(material)
                if tint is not None:  # OBJ's Kd multiplies map_Kd
                    self._texture = self._texture * tint[None, None, :]
            else:
                color = _material_color(material)
                self._flat = DEFAULT_COLOR if color is None else color
        elif isinstance(visual, trimesh.visual.ColorVisuals) and visual.defined:
            if visual.kind == "vertex":
                vc = np.asarray(visual.vertex_colors[:, :3], dtype=np.float32) / 255.0
                self._face_colors = vc[faces]
            else:
                fc = np.asarray(visual.face_colors[:, :3], dtype=np.float32) / 255.0
                self._face_colors = np.repeat(fc[:, None, :], 3, axis=1)

    def lookup(self, triangle: np.ndarray, barycentric: np.ndarray) -> np.ndarray:
        """Colours (R, 3) in [0, 1] for hits on faces (R,) at barycentric coords (R, 3)."""
        if self._texture is not None and self._face_uv is not None:  # set together
            uv = np.einsum("rk,rkd->rd", barycentric, self._face_uv[triangle])
            h, w = self._texture.shape[:2]
            # UV origin is the image's bottom-left corner; wrap repeats the texture as GL does.
            col = np.mod(uv[:, 0], 1.0) * (w - 1)
            row = (1.0 - np.mod(uv[:, 1], 1.0)) * (h - 1)
            return self._texture[np.rint(row).astype(int), np.rint(col).astype(int)]
        if self._face_colors is not None:
            return np.einsum("rk,rkd->rd", barycentric, self._face_colors[triangle])
        return np.broadcast_to(self._flat, (len(triangle), 3))


def _material_color(material) -> np.ndarray | None:
    for name in ("diffuse", "main_color", "baseColorFactor"):
        value = getattr(material, name, None)
        if value is not None:
            arr = np.asarray(value, dtype=np.float32)[:3]
            return arr / 255.0 if arr.max() > 1.0 else arr
    return None
