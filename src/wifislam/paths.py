"""Where wifislam keeps files of its own (a base module: it imports nothing of the package).

The cache folder is ``$WIFISLAM_CACHE`` if set, else ``$XDG_CACHE_HOME/wifislam``, else
``~/.cache/wifislam``. It holds downloaded data sets (:mod:`wifislam.data.fetch`) and JAX's
compilation cache (``jax/``, :func:`wifislam._jax.enable_compilation_cache`).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_dir"]


def cache_dir() -> Path:
    """The folder where downloads and compilations are kept; not created here."""
    env = os.environ.get("WIFISLAM_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "wifislam"
