"""Comparing two methods by their errors over the same seeds: :func:`paired_verdict`."""

from __future__ import annotations

import numpy as np

__all__ = ["paired_verdict"]


def paired_verdict(errors_a, errors_b) -> str:
    """Whether method a's per-seed errors are lower than b's, by a paired comparison.

    The runs are paired by seed (same seed, same split). With differences ``d = a - b``: "**better**"
    when ``mean(d) < -2 SE``, "**worse**" when ``mean(d) > 2 SE`` (``SE = std(d) / sqrt(k)``, ddof 1,
    about a 95 % interval), otherwise "**no different** within the seed spread". Returns the words
    with the mean difference and its SE.
    """
    a, b = np.asarray(errors_a, float), np.asarray(errors_b, float)
    k = min(a.size, b.size)
    if k == 0:
        return "**not compared** (no runs)"
    d = a[:k] - b[:k]
    if k < 2:
        return f"**not judged** (one run; difference {d[0]:+.2f} m)"
    se = float(d.std(ddof=1) / np.sqrt(k))
    mean = float(d.mean())
    words = ("**better**" if mean < -2 * se else "**worse**" if mean > 2 * se
             else "**no different** within the seed spread")
    return f"{words} (paired over {k} seeds: {mean:+.2f} ± {se:.2f} m)"
