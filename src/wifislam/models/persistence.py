"""Saving and loading fitted models without pickle.

A model is two files side by side:

* ``model.npz``: every array (``numpy.savez``; read back with ``allow_pickle=False``);
* ``model.json``: metadata: ``format`` = "wifislam-model", ``schema_version``, the package
  version, the method, its settings, the AP list, the preprocessing and scalar results.

Both are written atomically. Loading checks the format tag, the schema version and that every
array the metadata promises is present, and raises :class:`~wifislam.errors.ModelFileError` with
the file name otherwise.
"""

from __future__ import annotations

import io as _io
import json
import zipfile
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import ModelFileError
from ..io import atomic_open, write_json

__all__ = ["save_model", "load_model", "SCHEMA_VERSION", "model_paths"]

SCHEMA_VERSION = 1
FORMAT_TAG = "wifislam-model"


def model_paths(path) -> tuple[Path, Path]:
    """(npz, json) for a folder (``model.npz``/``model.json`` inside) or a path with either suffix."""
    path = Path(path)
    if path.suffix in (".npz", ".json"):
        return path.with_suffix(".npz"), path.with_suffix(".json")
    return path / "model.npz", path / "model.json"


def save_model(model, path) -> tuple[Path, Path]:
    """Write ``model`` to ``path`` (a folder, or a ``.npz``/``.json`` path). Returns both paths."""
    model._check_fitted()
    npz_path, json_path = model_paths(path)
    arrays, meta = model._save_state()
    for k, v in arrays.items():
        if np.asarray(v).dtype == object:
            raise ModelFileError(f"cannot save array '{k}' of dtype object")
    buf = _io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    with atomic_open(npz_path, "wb") as fh:
        fh.write(buf.getvalue())
    meta = {
        "format": FORMAT_TAG,
        "schema_version": SCHEMA_VERSION,
        "wifislam_version": __version__,
        "method": model.method,
        "arrays": sorted(arrays),
        **meta,
    }
    write_json(json_path, meta)
    return npz_path, json_path


def load_model(path):
    """Read a model written by :func:`save_model`."""
    npz_path, json_path = model_paths(path)
    for p in (json_path, npz_path):
        if not p.exists():
            raise ModelFileError(f"{p}: no such file (a model is model.json + model.npz)")
    try:
        meta = json.loads(json_path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{json_path}: not a wifislam model file (invalid JSON: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_TAG:
        raise ModelFileError(f"{json_path}: not a wifislam model file (no '{FORMAT_TAG}' tag)")
    version = meta.get("schema_version")
    if version != SCHEMA_VERSION:
        raise ModelFileError(
            f"{json_path}: model schema version {version} (written by wifislam "
            f"{meta.get('wifislam_version', '?')}); this wifislam ({__version__}) reads version "
            f"{SCHEMA_VERSION}. Refit the model with this version."
        )
    from .registry import METHODS

    info = METHODS.get(meta.get("method"))
    if info is None or not info.label_free:
        raise ModelFileError(f"{json_path}: unknown method {meta.get('method')!r}")
    cls = info.model_class()
    try:
        with np.load(npz_path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ModelFileError(f"{npz_path}: corrupt model arrays ({exc})") from None
    missing = sorted(set(meta.get("arrays", [])) - set(arrays))
    if missing:
        raise ModelFileError(f"{npz_path}: arrays missing: {', '.join(missing[:5])}")
    try:
        return cls._load_state(arrays, meta)
    except ModelFileError:
        raise
    except (KeyError, ValueError, TypeError) as exc:
        raise ModelFileError(f"{json_path}: inconsistent model file ({exc})") from None
