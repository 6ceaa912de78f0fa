"""Contact sheets: a labelled grid of images in one array."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw, ImageFont


def contact_sheet(images: list[np.ndarray], labels: list[str] | None = None, columns: int = 4,
                  pad: int = 4, background: tuple[int, int, int] = (255, 255, 255)
                  ) -> np.ndarray:
    """Tile images into a grid with a text label under each; returns (H, W, 3) uint8.

    images: (h, w, 3) uint8 or (h, w) bool/uint8/float (grey, floats in [0, 1]) arrays; cells
    take the largest image's size, smaller images are centred. labels: one string per image
    (or None for no labels). columns: images per row (fewer if there are fewer images).
    """
    if not images:
        raise ValueError("contact_sheet needs at least one image")
    if labels is not None and len(labels) != len(images):
        raise ValueError(f"got {len(images)} images but {len(labels)} labels")
    if columns < 1:
        raise ValueError(f"columns must be >= 1, got {columns}")
    tiles = [_as_rgb(im) for im in images]
    cell_h = max(t.shape[0] for t in tiles)
    cell_w = max(t.shape[1] for t in tiles)
    font_size = max(10, min(16, cell_w // 12))
    font = ImageFont.load_default(size=font_size)
    label_h = 0 if labels is None else int(font_size * 1.5)
    columns = min(columns, len(tiles))
    rows = -(-len(tiles) // columns)
    sheet = Image.new("RGB", (columns * (cell_w + pad) + pad,
                              rows * (cell_h + label_h + pad) + pad), background)
    draw = ImageDraw.Draw(sheet)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, columns)
        x0 = pad + c * (cell_w + pad)
        y0 = pad + r * (cell_h + label_h + pad)
        sheet.paste(Image.fromarray(tile), (x0 + (cell_w - tile.shape[1]) // 2,
                                            y0 + (cell_h - tile.shape[0]) // 2))
        if labels is not None:
            text = _fit(draw, labels[i], font, cell_w)
            width = draw.textlength(text, font=font)
            draw.text((x0 + (cell_w - width) / 2, y0 + cell_h + 0.2 * font_size), text,
                      fill=(20, 20, 20), font=font)
    return np.asarray(sheet)


def _as_rgb(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype == bool:
        image = image.astype(np.uint8) * 255
    elif image.dtype.kind == "f":
        image = np.clip(image * 255 + 0.5, 0, 255).astype(np.uint8)
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=-1)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ValueError(f"images must be (h, w), (h, w, 3) or (h, w, 4), got {image.shape}")
    return np.ascontiguousarray(image[..., :3].astype(np.uint8))


def _fit(draw: ImageDraw.ImageDraw, text: str, font, width: int) -> str:
    """Shorten ``text`` with an ellipsis until it fits in ``width`` pixels."""
    if draw.textlength(text, font=font) <= width:
        return text
    while text and draw.textlength(text + "…", font=font) > width:
        text = text[:-1]
    return text + "…"
