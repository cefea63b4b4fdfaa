"""Procedural drawing shared by the tasks: a supersampled canvas, shapes and lighting.

Scenes are painted at twice the output size on a float canvas, lit (brightness, colour
tint, a directional gradient), box-filtered down to the output size and lightly noised.
Everything random comes from the Generator the caller passes in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from enslsr.errors import ConfigError

SUPERSAMPLE = 2


def check_size(size: int) -> int:
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not 16 <= size <= 512:
        raise ConfigError(f"image size must be an integer in [16, 512], got {size!r}", "size")
    return int(size)


def new_canvas(size: int, top: tuple[float, float, float], bottom: tuple[float, float, float]):
    """A (S, S, 3) float canvas, S = SUPERSAMPLE * size, with a vertical colour gradient."""
    s = SUPERSAMPLE * size
    t = np.linspace(0.0, 1.0, s, dtype=np.float32)[:, None, None]
    col = (1 - t) * np.asarray(top, np.float32) + t * np.asarray(bottom, np.float32)
    return np.repeat(col, s, axis=1)


def fill_rect(canvas: np.ndarray, u0: float, v0: float, u1: float, v1: float, color) -> None:
    """Paint the rectangle [u0, u1) x [v0, v1) (fractions of the image) with a colour or array."""
    s = canvas.shape[0]
    x0, x1 = (int(round(np.clip(u, 0, 1) * s)) for u in (u0, u1))
    y0, y1 = (int(round(np.clip(v, 0, 1) * s)) for v in (v0, v1))
    if x1 <= x0 or y1 <= y0:
        return
    if callable(color):
        canvas[y0:y1, x0:x1] = color(y1 - y0, x1 - x0)
    else:
        canvas[y0:y1, x0:x1] = np.asarray(color, np.float32)


def fill_disc(canvas: np.ndarray, u: float, v: float, r: float, color) -> None:
    """Paint a disc centred at (u, v) with radius r (fractions of the image), shaded a little."""
    s = canvas.shape[0]
    cx, cy, rad = u * s, v * s, r * s
    x0, x1 = max(int(cx - rad) - 1, 0), min(int(cx + rad) + 2, s)
    y0, y1 = max(int(cy - rad) - 1, 0), min(int(cy + rad) + 2, s)
    if x1 <= x0 or y1 <= y0:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
    d2 = ((xx + 0.5 - cx) ** 2 + (yy + 0.5 - cy) ** 2) / max(rad * rad, 1e-6)
    mask = d2 <= 1.0
    shade = (1.15 - 0.3 * np.clip(d2, 0, 1))[..., None]  # a highlight towards the centre
    patch = canvas[y0:y1, x0:x1]
    patch[mask] = (np.asarray(color, np.float32) * shade)[mask]


def pull_colors(colors, contrast: float) -> tuple[np.ndarray, ...]:
    """The palette ``colors`` with each colour moved toward the palette's mean: at
    ``contrast`` 1.0 the colours themselves, at 0.5 half-way to the mean (objects of
    different kinds then look more alike, a harder task)."""
    pal = np.asarray(colors, np.float32)
    if contrast != 1.0:
        mean = pal.mean(axis=0)
        pal = mean + np.float32(contrast) * (pal - mean)
    return tuple(pal)


@dataclass(frozen=True)
class Lighting:
    """Task-irrelevant lighting: overall brightness, a colour tint and a directional ramp."""

    brightness: float
    tint: tuple[float, float, float]
    ramp: float
    direction: float

    @classmethod
    def sample(cls, rng: np.random.Generator, strength: float = 1.0) -> Lighting:
        return cls(
            brightness=float(1.0 + strength * rng.uniform(-0.15, 0.15)),
            tint=tuple(float(1.0 + strength * t) for t in rng.uniform(-0.06, 0.06, 3)),
            ramp=float(strength * rng.uniform(0.0, 0.2)),
            direction=float(rng.uniform(0.0, 2 * np.pi)),
        )

    def apply(self, canvas: np.ndarray) -> np.ndarray:
        s = canvas.shape[0]
        g = np.linspace(-0.5, 0.5, s, dtype=np.float32)
        ramp = np.cos(self.direction) * g[None, :] + np.sin(self.direction) * g[:, None]
        gain = self.brightness * (1.0 + 2.0 * self.ramp * ramp)
        return canvas * gain[..., None] * np.asarray(self.tint, np.float32)


def downsample(canvas: np.ndarray) -> np.ndarray:
    """The supersampled canvas at the output size (box filter), float."""
    s = canvas.shape[0] // SUPERSAMPLE
    return canvas.reshape(s, SUPERSAMPLE, s, SUPERSAMPLE, 3).mean(axis=(1, 3))


def finish(canvas: np.ndarray, rng: np.random.Generator, noise: float = 0.015) -> np.ndarray:
    """Downsample the supersampled canvas, add pixel noise, return RGB uint8."""
    img = downsample(canvas)
    img = img + rng.normal(0.0, noise, img.shape).astype(np.float32)
    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
