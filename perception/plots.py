"""Pictures of perception results, written atomically with matplotlib's Agg backend."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["plot_vfh"]

# One colour per VFH component (f1, f2, f3, f4, viewpoint), as in the thesis's Fig. 4.18.
_VFH_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def plot_vfh(descriptor: np.ndarray, path: str | os.PathLike[str], title: str | None = None) -> Path:
    """Save a bar plot of a 308-bin VFH with its five components coloured and labelled; return the path.

    The image format follows the suffix of ``path`` (e.g. ``.png``, ``.pdf``); the file is written to a
    temporary name in the same folder and moved into place, so readers never see half a picture.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # no pyplot, no global backend state
    from matplotlib.figure import Figure

    from perception.vfh import N_BINS, VFH_COMPONENTS

    hist = np.asarray(descriptor)
    if hist.dtype.kind not in "fiu" or hist.shape != (N_BINS,):
        raise ValueError(f"descriptor must be a real array of shape ({N_BINS},), got {hist.shape} "
                         f"{hist.dtype}")
    hist = np.nan_to_num(hist.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    out = Path(path)
    if not out.suffix:
        raise ValueError(f"path must have an image suffix such as .png, got {str(out)!r}")
    if not out.parent.is_dir():
        raise ValueError(f"path's folder does not exist: {str(out.parent)!r}")

    fig = Figure(figsize=(10.0, 3.6), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for (name, start, end), colour in zip(VFH_COMPONENTS, _VFH_COLOURS, strict=True):
        bins = np.arange(start, end)
        ax.bar(bins, hist[start:end], width=1.0, align="edge", color=colour, label=name)
        ax.axvline(start, color="0.8", linewidth=0.6, zorder=0)
    ax.set_xlim(0, N_BINS)
    ax.set_xlabel("bin")
    ax.set_ylabel("bin value (% with normalised bins)")
    ax.set_title(title if title is not None else "Viewpoint Feature Histogram (308 bins)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=8, ncol=5, frameon=False)
    fig.tight_layout()

    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=out.suffix, dir=out.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fig.savefig(fh, format=out.suffix.lstrip(".").lower())
        os.chmod(tmp, 0o644)  # mkstemp makes the file private; a picture is for everyone to read
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return out
