"""Drawing on rendered frames: the goal's tolerance circle, and a text overlay for videos.

PyBullet draws the goal to scale, a sphere of the success tolerance's radius:
about 5 px across in a 480 px frame of a 3 m arm, easy to miss. So
:func:`draw_goal` also draws, in image space, the tolerance circle's outline
(never under :data:`MIN_GOAL_RADIUS_PX`) and a crosshair around it.
:func:`annotate` writes a few lines of text in the top-left corner and, on an
episode's last frames, a banner with its outcome. Pillow (a dependency of
matplotlib) does the drawing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFont

GOAL_RGB = (20, 160, 60)
#: The smallest radius [px] the goal's circle is drawn with.
MIN_GOAL_RADIUS_PX = 5.0
#: Banner colours per outcome.
OUTCOME_RGB = {"success": (20, 140, 50), "collision": (200, 30, 30), "time out": (90, 90, 90)}


def _font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    # Pillow's built-in font, scalable since Pillow 10.1; the fixed bitmap one before.
    try:
        return ImageFont.load_default(size=size)
    except TypeError:
        return ImageFont.load_default()


def draw_goal(frame: NDArray[np.uint8], centre: Sequence[float], radius: float) -> NDArray[np.uint8]:
    """The frame with the goal's circle and a crosshair drawn on it.

    Args:
        frame: ``(H, W, 3)`` uint8 image (not modified).
        centre: ``(column, row)`` of the goal [px].
        radius: The tolerance's radius in the image [px]; drawn at least :data:`MIN_GOAL_RADIUS_PX`.

    Returns:
        A new ``(H, W, 3)`` uint8 image.
    """
    image = Image.fromarray(np.ascontiguousarray(frame))
    draw = ImageDraw.Draw(image)
    x, y = float(centre[0]), float(centre[1])
    r = max(float(radius), MIN_GOAL_RADIUS_PX)
    width = max(1, round(min(frame.shape[:2]) / 240))
    draw.ellipse((x - r, y - r, x + r, y + r), outline=GOAL_RGB, width=width)
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        draw.line((x + dx * 1.5 * r, y + dy * 1.5 * r, x + dx * 3.0 * r, y + dy * 3.0 * r), fill=GOAL_RGB, width=width)
    return np.asarray(image, dtype=np.uint8).copy()


def annotate(frame: NDArray[np.uint8], lines: Sequence[str], outcome: str | None = None) -> NDArray[np.uint8]:
    """The frame with ``lines`` of text at the top left and, if given, an ``outcome`` banner at the bottom.

    Args:
        frame: ``(H, W, 3)`` uint8 image (not modified).
        lines: Text lines, e.g. the step and the distances.
        outcome: ``"success"``, ``"collision"``, ``"time out"`` or ``None``.

    Returns:
        A new ``(H, W, 3)`` uint8 image.
    """
    if outcome is not None and outcome not in OUTCOME_RGB:
        raise ValueError(f"outcome must be one of {sorted(OUTCOME_RGB)} or None, got {outcome!r}")
    image = Image.fromarray(np.ascontiguousarray(frame))
    draw = ImageDraw.Draw(image)
    height, width = frame.shape[:2]
    size = max(8, round(height / 32))
    font = _font(size)
    for index, line in enumerate(lines):
        draw.text((0.5 * size, 0.4 * size + 1.25 * size * index), line, fill=(0, 0, 0), font=font)
    if outcome is not None:
        banner = _font(2 * size)
        text = outcome.upper()
        left, top, right, bottom = draw.textbbox((0, 0), text, font=banner)
        x, y = 0.5 * (width - (right - left)), height - 1.5 * (bottom - top) - 0.5 * size
        pad = 0.4 * size
        draw.rectangle((x - pad, y - pad + top, x + (right - left) + pad, y + bottom + pad), fill=OUTCOME_RGB[outcome])
        draw.text((x - left, y), text, fill=(255, 255, 255), font=banner)
    return np.asarray(image, dtype=np.uint8).copy()


def outcome_of(info: dict[str, object], truncated: bool) -> str | None:
    """``"success"``, ``"collision"`` or ``"time out"`` from a step's ``info`` and ``truncated`` flag; else ``None``."""
    if info.get("collision"):
        return "collision"
    if info.get("is_success"):
        return "success"
    return "time out" if truncated else None
