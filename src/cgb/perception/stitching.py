"""Stitching frames into id-labelled grid images, and drawing marks and boxes for VLM prompts.

VLM-Grounder's dynamic stitching: the number of views decides how many tiles
one stitched image holds, so that a call never sends more than ``max_images``
images. The grids (rows x cols) by total view count are 4x1 up to 24 views,
2x4 up to 48, 8x2 up to 96 and 9x3 up to 162. Past 162 views the tiles per
image grow to ``ceil(n / max_images)``, laid out in the near-square grid that
keeps the stitched image closest to square (so tiles stay as large as
possible). Views are spread evenly over the images (sizes differ by at most
one) and an image with fewer views than its grid uses a smaller grid, not
blank tiles. Each tile carries its id in the upper-left corner, white on a
filled black box. The stitched image is shrunk so its longer side is at most
``long_side``; it is never enlarged (that adds tokens, not information).

All drawing is Pillow / numpy; no per-pixel Python loops.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from cgb.frame import Frame
from cgb.perception.detections import Detections2D

GRIDS: tuple[tuple[int, tuple[int, int]], ...] = (
    (24, (4, 1)),
    (48, (2, 4)),
    (96, (8, 2)),
    (162, (9, 3)),
)
"""(max total views, (rows, cols) per stitched image), VLM-Grounder's table."""

ImageLike = Frame | np.ndarray | Image.Image


def to_image(item: ImageLike) -> Image.Image:
    """A PIL RGB image from a ``Frame``, an (H, W, 3) uint8 array or a PIL image."""
    if isinstance(item, Frame):
        return Image.fromarray(np.ascontiguousarray(item.rgb), "RGB")
    if isinstance(item, Image.Image):
        return item if item.mode == "RGB" else item.convert("RGB")
    arr = np.asarray(item)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"stitching: expected an (H, W, 3) image, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise ValueError(f"stitching: expected uint8 RGB, got {arr.dtype}")
    return Image.fromarray(np.ascontiguousarray(arr), "RGB")


@lru_cache(maxsize=64)
def font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    """Pillow's bundled scalable font at ``size`` pixels (cached)."""
    return ImageFont.load_default(size=max(8, int(size)))


def _square_grid(tiles: int, aspect: float) -> tuple[int, int]:
    """(rows, cols) holding ``tiles`` tiles of width/height ``aspect`` closest to a square image."""
    best: tuple[float, int, int] | None = None
    for rows in range(1, tiles + 1):
        cols = math.ceil(tiles / rows)
        if (rows - 1) * cols >= tiles:
            continue  # an empty row
        badness = abs(math.log(cols * aspect / rows))
        if best is None or badness < best[0]:
            best = (badness, rows, cols)
    assert best is not None
    return best[1], best[2]


def grid_for(n_views: int, *, max_images: int = 6, aspect: float = 4 / 3) -> tuple[int, int]:
    """(rows, cols) of one stitched image for ``n_views`` views in total.

    VLM-Grounder's table while it keeps ``n_views`` within ``max_images``
    images; otherwise a near-square grid of ``ceil(n_views / max_images)`` tiles.
    """
    if n_views < 1:
        raise ValueError(f"grid_for: need at least one view, got {n_views}")
    if max_images < 1:
        raise ValueError(f"grid_for: max_images must be >= 1, got {max_images}")
    for limit, (rows, cols) in GRIDS:
        if n_views <= limit and math.ceil(n_views / (rows * cols)) <= max_images:
            return rows, cols
    return _square_grid(math.ceil(n_views / max_images), aspect)


def plan_layout(n_views: int, *, max_images: int = 6, aspect: float = 4 / 3) -> list[tuple[int, int, int]]:
    """Per stitched image: (number of views, rows, cols). Views are spread evenly."""
    rows, cols = grid_for(n_views, max_images=max_images, aspect=aspect)
    per = rows * cols
    n_images = math.ceil(n_views / per)
    base, extra = divmod(n_views, n_images)
    plan = []
    for i in range(n_images):
        k = base + (1 if i < extra else 0)
        # A short image uses as few rows (and, with one row, columns) as it needs.
        c = min(cols, k)
        r = math.ceil(k / c)
        plan.append((k, r, c))
    return plan


def _shrink(img: Image.Image, w: int, h: int) -> Image.Image:
    """Shrink to (w, h): an integer box-reduce, then area averaging (fast, and no aliasing when shrinking)."""
    factor = min(img.width // w, img.height // h)
    if factor >= 2:
        img = img.reduce(factor)
    return img.resize((w, h), Image.BOX)


def shrink_to(image: ImageLike, long_side: int) -> Image.Image:
    """``image`` with its longer side shrunk to at most ``long_side`` (aspect kept, never enlarged)."""
    img = to_image(image)
    scale = long_side / max(img.size)
    if scale >= 1:
        return img
    return _shrink(img, max(1, int(img.width * scale)), max(1, int(img.height * scale)))


def _label(draw: ImageDraw.ImageDraw, xy: tuple[int, int], text: str, size: int,
           fg: str = "white", bg: str = "black", anchor_centre: bool = False) -> None:
    """Text on a filled box; ``xy`` is the box's upper-left corner or, with ``anchor_centre``, its centre."""
    f = font(size)
    x0, y0, x1, y1 = draw.textbbox((0, 0), text, font=f)
    pad = max(2, size // 6)
    w, h = x1 - x0 + 2 * pad, y1 - y0 + 2 * pad
    x, y = xy
    if anchor_centre:
        x, y = int(x - w / 2), int(y - h / 2)
    draw.rectangle([x, y, x + w, y + h], fill=bg)
    draw.text((x + pad - x0, y + pad - y0), text, fill=fg, font=f)


def stitch(
    frames_or_images: Sequence[ImageLike],
    ids: Sequence[int | str],
    *,
    max_images: int = 6,
    long_side: int = 2048,
    label_scale: float = 0.16,
) -> list[Image.Image]:
    """Stitch views into at most ``max_images`` grid images, each tile labelled with its id.

    ``ids[i]`` is drawn on ``frames_or_images[i]``; views keep their order
    (row-major within an image, images in sequence). Tiles take the first
    view's size (others are fitted inside, aspect kept, on black). Labels are
    ``label_scale`` x the tile height, drawn after resizing so they stay
    readable. Returns PIL RGB images with longer side <= ``long_side``.
    """
    n = len(frames_or_images)
    if n != len(ids):
        raise ValueError(f"stitch: {n} images but {len(ids)} ids")
    if n == 0:
        return []
    first = to_image(frames_or_images[0])
    w0, h0 = first.size
    plan = plan_layout(n, max_images=max_images, aspect=w0 / h0)
    jobs: list[tuple[int, int, int]] = []  # (view index, tile width, tile height)
    for k, rows, cols in plan:
        scale = min(1.0, long_side / max(cols * w0, rows * h0))
        tw, th = max(1, int(w0 * scale)), max(1, int(h0 * scale))
        base = len(jobs)
        jobs.extend((base + j, tw, th) for j in range(k))

    def make_tile(job: tuple[int, int, int]) -> tuple[Image.Image, int, int]:
        i, tw, th = job
        img = first if i == 0 else to_image(frames_or_images[i])
        if img.size == (tw, th):
            return img, 0, 0
        if img.size == (w0, h0):  # the common case: fill the tile exactly (no rounding seams)
            return _shrink(img, tw, th), 0, 0
        fit = min(tw / img.width, th / img.height)
        sw, sh = max(1, int(img.width * fit)), max(1, int(img.height * fit))
        return _shrink(img, sw, sh), (tw - sw) // 2, (th - sh) // 2

    # Pillow releases the GIL while resizing, so threads use every core.
    if n >= 8:
        with ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 1)) as pool:
            tiles = list(pool.map(make_tile, jobs))
    else:
        tiles = [make_tile(j) for j in jobs]

    out: list[Image.Image] = []
    start = 0
    for k, rows, cols in plan:
        tw, th = jobs[start][1], jobs[start][2]
        canvas = Image.new("RGB", (cols * tw, rows * th))
        draw = ImageDraw.Draw(canvas)
        longest = max(len(str(ids[start + j])) for j in range(k))
        # Digits are ~0.6 em wide: keep the longest label within 80% of the tile's width.
        size = max(8, min(int(th * label_scale), int(0.8 * tw / (0.6 * longest))))
        for j in range(k):
            tile, ox, oy = tiles[start + j]
            r, c = divmod(j, cols)
            canvas.paste(tile, (c * tw + ox, r * th + oy))
            _label(draw, (c * tw, r * th), str(ids[start + j]), size)
        out.append(canvas)
        start += k
    return out


def annotate_boxes(
    image: ImageLike,
    detections: Detections2D,
    *,
    marks: bool = True,
    outlines: bool = True,
    labels: Sequence[int | str] | None = None,
) -> Image.Image:
    """A copy of ``image`` with detection ``i`` numbered ``labels[i]`` (default ``i``).

    ``marks``: the number sits at the box centre (white on black, as the
    box-choice prompt says); otherwise at the box's upper-left corner.
    ``outlines`` draws each box's rectangle.
    """
    img = to_image(image).copy()
    if labels is not None and len(labels) != len(detections):
        raise ValueError(f"annotate_boxes: {len(detections)} boxes but {len(labels)} labels")
    draw = ImageDraw.Draw(img)
    size = max(12, min(img.size) // 14)
    width = max(1, min(img.size) // 200)
    palette = ("#ff3b30", "#0a84ff", "#ffcc00", "#af52de", "#ff9500", "#00c7be", "#ff2d55")  # no green: that is the reference box
    for i, (box, centre) in enumerate(zip(detections.xyxy, detections.centers, strict=True)):
        text = str(labels[i] if labels is not None else i)
        if outlines:
            draw.rectangle([float(v) for v in box], outline=palette[i % len(palette)], width=width)
        if marks:
            _label(draw, (int(centre[0]), int(centre[1])), text, size, anchor_centre=True)
        else:
            _label(draw, (int(box[0]), int(box[1])), text, size)
    return img


def draw_reference_box(image: ImageLike, xyxy: Sequence[float] | np.ndarray, label: str = "refer") -> Image.Image:
    """A copy of ``image`` with a green box at ``xyxy`` and ``label`` in red in the upper-left corner."""
    img = to_image(image).copy()
    box = [float(v) for v in np.asarray(xyxy, dtype=np.float64).reshape(4)]
    draw = ImageDraw.Draw(img)
    draw.rectangle(box, outline=(0, 255, 0), width=max(2, min(img.size) // 120))
    if label:
        _label(draw, (0, 0), label, max(12, min(img.size) // 10), fg="red", bg="white")
    return img
