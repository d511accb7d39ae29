"""Where the package's assets live (``assets/`` at the repository root, or ``$LT_ENV_ASSETS``)."""

from __future__ import annotations

import os
from pathlib import Path

ASSETS_DIR = Path(os.environ.get("LT_ENV_ASSETS", Path(__file__).resolve().parents[1] / "assets"))


def asset_path(relative: str | os.PathLike) -> Path:
    """Absolute path of an asset given relative to ``assets/``; absolute paths pass through."""
    p = Path(relative)
    return p if p.is_absolute() else ASSETS_DIR / p
