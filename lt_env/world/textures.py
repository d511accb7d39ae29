"""Procedural textures of the warehouse (cardboard, concrete floor, yellow-black stripes).

Generated once from a seeded generator and saved as small PNGs to ``assets/textures/``; the builder
loads them from there and regenerates any that are missing. Run ``python -m lt_env.world.textures``
to rewrite them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from lt_env.paths import asset_path
from lt_env.world.models import PALETTE

__all__ = [
    "TEXTURE_SEED",
    "cardboard",
    "concrete",
    "ensure_textures",
    "generate_textures",
    "palette",
    "stripes",
]

TEXTURE_SEED = 20210401  # fixed, so the committed PNGs can be reproduced bit for bit
_SIZE = 128  # px, side of every texture


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Tileable value noise in [0, 1]: a random ``cells`` x ``cells`` grid, bilinearly upsampled."""
    grid = rng.random((cells, cells))
    t = np.arange(size) * cells / size
    i0 = np.floor(t).astype(int)
    f = t - i0
    f = f * f * (3 - 2 * f)
    i1 = (i0 + 1) % cells
    rows = grid[i0][:, i0] * (1 - f)[None, :] + grid[i0][:, i1] * f[None, :]
    rows1 = grid[i1][:, i0] * (1 - f)[None, :] + grid[i1][:, i1] * f[None, :]
    return rows * (1 - f)[:, None] + rows1 * f[:, None]


def cardboard(rng: np.random.Generator, base: tuple[int, int, int]) -> np.ndarray:
    """Corrugated-cardboard look: brown base, fibre noise, faint flutes, a tape band, dark edges."""
    n = _SIZE
    noise = 0.6 * _smooth_noise(rng, n, 8) + 0.4 * rng.random((n, n))
    img = np.asarray(base, dtype=np.float64)[None, None, :] * (0.88 + 0.2 * noise[..., None])
    flutes = 0.03 * np.sin(np.arange(n) * 2 * np.pi / 6.0)
    img *= (1.0 + flutes)[None, :, None]
    tape = slice(int(n * 0.44), int(n * 0.56))
    img[:, tape] = np.asarray(base) * 1.12 + 18  # glossy packing tape, slightly lighter
    edge = np.ones(n)
    edge[:3] = edge[-3:] = 0.7
    img *= np.minimum(edge[:, None], edge[None, :])[..., None]
    if rng.random() < 0.7:  # a white shipping label on most boxes
        y0, x0 = int(n * 0.12), int(n * 0.64)
        img[y0 : y0 + 22, x0 : x0 + 34] = 232
        img[y0 + 4 : y0 + 18 : 4, x0 + 4 : x0 + 30] = 60  # printed lines
    return np.clip(img, 0, 255).astype(np.uint8)


def concrete(rng: np.random.Generator) -> np.ndarray:
    """Grey, tileable concrete floor with mottling and a faint joint line at the tile border."""
    n = _SIZE
    mott = 0.55 * _smooth_noise(rng, n, 4) + 0.3 * _smooth_noise(rng, n, 16) + 0.15 * rng.random((n, n))
    g = 118 + 40 * (mott - 0.5)
    g[:1, :] *= 0.72
    g[:, :1] *= 0.72
    img = np.stack([g, g * 0.99, g * 0.96], axis=-1)
    return np.clip(img, 0, 255).astype(np.uint8)


def stripes() -> np.ndarray:
    """Yellow-black 45-degree safety stripes, tileable in both directions (one period per tile)."""
    n = _SIZE
    i, j = np.mgrid[0:n, 0:n]
    yellow = ((i + j) % n) < n // 2
    img = np.where(yellow[..., None], np.array([235, 190, 20]), np.array([25, 25, 22]))
    return img.astype(np.uint8)


def palette(colors) -> np.ndarray:
    """Flat colour cells (row-major, ``PALETTE_CELLS`` per row) that meshes index by UV."""
    from lt_env.world.meshes import PALETTE_CELLS

    cell = 8
    img = np.zeros((PALETTE_CELLS * cell, PALETTE_CELLS * cell, 3), dtype=np.uint8)
    for k, rgba in enumerate(colors):
        r, c = divmod(k, PALETTE_CELLS)
        img[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell] = np.round(np.asarray(rgba[:3]) * 255)
    return img


def generate_textures(out_dir: str | Path, rng: np.random.Generator) -> list[Path]:
    """Write all textures as PNG to ``out_dir``; return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    images = {
        "cardboard_0.png": cardboard(rng, (176, 132, 84)),
        "cardboard_1.png": cardboard(rng, (160, 116, 70)),
        "cardboard_2.png": cardboard(rng, (190, 152, 104)),
        "concrete.png": concrete(rng),
        "stripes.png": stripes(),
        "palette.png": palette(PALETTE),
    }
    paths = []
    for name, img in images.items():
        p = out / name
        Image.fromarray(img).save(p, optimize=True)
        paths.append(p)
    return paths


def ensure_textures(names: list[str] | tuple[str, ...]) -> Path:
    """Directory holding all ``names``; regenerate the set into ``assets/textures/`` if one is missing."""
    d = asset_path("textures")
    if not all((d / n).is_file() for n in names):
        generate_textures(d, np.random.default_rng(TEXTURE_SEED))
    return d


if __name__ == "__main__":
    for path in generate_textures(asset_path("textures"), np.random.default_rng(TEXTURE_SEED)):
        print(path, path.stat().st_size, "bytes")
