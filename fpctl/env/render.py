"""The environment's ``rgb_array`` frame: the arm, the wall, the target and the wall force.

Drawn with Pillow from plain numbers, fast enough to record videos; the figures
of :mod:`fpctl.plots` use the same frame for animations.
"""

from __future__ import annotations

import numpy as np

__all__ = ["render_arm"]

_SIZE = 480
_HALF = 1.0  # the frame shows [-1, 1] m in x and y


def _px(x: float, y: float) -> tuple[float, float]:
    s = _SIZE / (2 * _HALF)
    return ((x + _HALF) * s, (_HALF - y) * s)


def render_arm(points: np.ndarray, f_x: float, wall_x: float, target_y: float) -> np.ndarray:
    """An RGB frame (H, W, 3, uint8) of the arm, the wall, the target and the wall force.

    Parameters
    ----------
    points : array of shape (n + 1, 2)
        The joint origins and then the end effector in the plane (m), as
        :meth:`fpctl.model.ArmModel.points` gives them.
    f_x : float
        The wall's normal force on the end effector (N), drawn as an arrow of 1 cm per newton.
    wall_x : float
        The wall's plane ``x = x_wall`` (m).
    target_y : float
        The target height (m); the target point is ``(x_wall, target_y)``.
    """
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (_SIZE, _SIZE), (250, 250, 250))
    draw = ImageDraw.Draw(img)
    xw = wall_x
    # Wall.
    draw.rectangle([_px(xw, _HALF), _px(_HALF, -_HALF)], fill=(200, 200, 210))
    draw.line([_px(xw, _HALF), _px(xw, -_HALF)], fill=(90, 90, 110), width=2)
    # Target point p* = (x_wall, y*).
    tx, ty = _px(xw, target_y)
    draw.ellipse([tx - 6, ty - 6, tx + 6, ty + 6], outline=(210, 40, 40), width=2)
    # Links: joint origins then the end effector.
    pix = [_px(x, y) for x, y in points]
    draw.line(pix, fill=(40, 80, 160), width=8, joint="curve")
    for x, y in pix[:-1]:
        draw.ellipse([x - 7, y - 7, x + 7, y + 7], fill=(30, 30, 30))
    ex, ey = pix[-1]
    draw.ellipse([ex - 5, ey - 5, ex + 5, ey + 5], fill=(240, 140, 0))
    if f_x != 0.0:
        length = 0.01 * f_x * _SIZE / (2 * _HALF)
        draw.line([(ex, ey), (ex + length, ey)], fill=(0, 150, 60), width=4)
    draw.text((8, 8), f"F_x = {f_x:6.1f} N", fill=(0, 0, 0))
    return np.asarray(img, dtype=np.uint8)
