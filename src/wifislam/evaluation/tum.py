"""Trajectories in the TUM RGB-D format, as read by the ``evo`` SLAM evaluation tool.

One pose per line, space separated::

    timestamp tx ty tz qx qy qz qw

WiFi-SLAM trajectories are planar, so ``tz = 0`` and the orientation is the identity quaternion
``0 0 0 1``. Lines starting with ``#`` are comments. Compare two files with, for example::

    evo_ape tum reference.txt estimate.txt -as
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import WifiSlamError
from ..io import write_text

__all__ = ["write_tum", "read_tum", "TUM_HEADER"]

TUM_HEADER = "# timestamp tx ty tz qx qy qz qw"


def write_tum(path, times, xy, comment: str | None = None) -> Path:
    """Write a planar trajectory to ``path`` in the TUM format (atomically).

    Parameters
    ----------
    path:
        Output file.
    times:
        ``(n,)`` timestamps in seconds.
    xy:
        ``(n, 2)`` positions (metres, or latent units). A row whose time or coordinates are
        NaN or infinite is skipped.
    comment:
        Optional extra text for a second ``#`` comment line (e.g. where the trajectory came from).

    Returns the path written.
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    p = np.asarray(xy, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise WifiSlamError(f"write_tum: xy must have shape (n, 2), got {p.shape}")
    if p.shape[0] != t.shape[0]:
        raise WifiSlamError(
            f"write_tum: {t.shape[0]} timestamps but {p.shape[0]} positions"
        )
    keep = np.isfinite(t) & np.all(np.isfinite(p), axis=1)
    lines = [TUM_HEADER]
    if comment:
        lines.extend("# " + part for part in str(comment).splitlines())
    for ti, (x, y) in zip(t[keep], p[keep]):
        lines.append(f"{ti:.6f} {x:.6f} {y:.6f} 0 0 0 0 1")
    return write_text(path, "\n".join(lines) + "\n")


def read_tum(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory file: ``(times (n,), xyz (n, 3))``; orientations are ignored."""
    path = Path(path)
    times: list[float] = []
    xyz: list[list[float]] = []
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            parts = line.replace(",", " ").split()
            if len(parts) != 8:
                raise WifiSlamError(
                    f"{path}: line {lineno}: expected 8 columns "
                    f"(timestamp tx ty tz qx qy qz qw), found {len(parts)}"
                )
            try:
                vals = [float(v) for v in parts]
            except ValueError:
                raise WifiSlamError(f"{path}: line {lineno}: non-numeric value") from None
            times.append(vals[0])
            xyz.append(vals[1:4])
    return np.asarray(times, dtype=float), np.asarray(xyz, dtype=float).reshape(-1, 3)
