"""Saving and loading fitted models without pickle.

A model is two files side by side:

* ``model.npz``: every array (``numpy.savez``; read back with ``allow_pickle=False``);
* ``model.json``: metadata: ``format`` = "wifislam-model", ``schema_version``, the package
  version, the method, its settings, the AP list, the preprocessing and scalar results.

Both are written atomically. ``model.json`` lists the arrays (``arrays``) and, for each, its
``dtype`` and ``shape`` (``array_specs``). Loading checks the format tag, the schema version and
that every array the metadata promises is present, then reads **only those arrays**: before an
array is read, its ``.npy`` header must give the dtype and shape that ``array_specs`` declares
(when the file has them), no object dtype, and a data size equal to what the zip member really
holds (a member that claims more than it holds is refused before any memory is allocated for it;
a compressed member is measured by streaming it). Members not listed are never read. Every
problem raises :class:`~wifislam.errors.ModelFileError` naming the file and the array.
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
    specs = {k: {"dtype": np.asarray(v).dtype.str, "shape": list(np.shape(v))}
             for k, v in sorted(arrays.items())}
    meta = {
        "format": FORMAT_TAG,
        "schema_version": SCHEMA_VERSION,
        "wifislam_version": __version__,
        "method": model.method,
        "arrays": sorted(arrays),
        "array_specs": specs,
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
    arrays = _read_arrays(npz_path, json_path, meta)
    try:
        return cls._load_state(arrays, meta)
    except ModelFileError:
        raise
    except (KeyError, ValueError, TypeError) as exc:
        raise ModelFileError(f"{json_path}: inconsistent model file ({exc})") from None


def _declared(json_path: Path, meta: dict) -> tuple[list[str], dict]:
    """The array names ``model.json`` lists and their specs (``{}`` for a file without them)."""
    names = meta.get("arrays", [])
    specs = meta.get("array_specs", {})
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise ModelFileError(f"{json_path}: 'arrays' must be a list of names")
    if not isinstance(specs, dict):
        raise ModelFileError(f"{json_path}: 'array_specs' must be an object")
    for name, spec in specs.items():
        ok = (isinstance(spec, dict) and isinstance(spec.get("dtype"), str)
              and isinstance(spec.get("shape"), list)
              and all(isinstance(d, int) and d >= 0 for d in spec["shape"]))
        if not ok:
            raise ModelFileError(f"{json_path}: array_specs of '{name}' must be "
                                 "{'dtype': str, 'shape': [int, ...]}")
    return names, specs


def _read_arrays(npz_path: Path, json_path: Path, meta: dict) -> dict:
    """The arrays ``model.json`` declares, each checked before it is read (module docstring)."""
    names, specs = _declared(json_path, meta)
    try:
        with zipfile.ZipFile(npz_path) as z:
            members = {info.filename: info for info in z.infolist()}
            missing = [n for n in names if n + ".npy" not in members]
            if missing:
                raise ModelFileError(f"{npz_path}: arrays missing: {', '.join(missing[:5])}")
            return {n: _read_member(z, members[n + ".npy"], n, specs.get(n), npz_path)
                    for n in names}
    except ModelFileError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, RuntimeError) as exc:
        raise ModelFileError(f"{npz_path}: corrupt model arrays ({exc})") from None


def _read_member(z: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, spec: dict | None,
                 npz_path: Path) -> np.ndarray:
    def bad(why: str) -> ModelFileError:
        return ModelFileError(f"{npz_path}: array '{name}': {why}")

    with z.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise bad(f"unsupported .npy version {version}")
        header = fh.tell()
    if dtype.hasobject:
        raise bad("object arrays are not read (a model holds numbers and strings only)")
    if spec is not None:
        if dtype.str != spec["dtype"] or list(shape) != spec["shape"]:
            raise bad(f"dtype {dtype.str} and shape {list(shape)} differ from model.json's "
                      f"{spec['dtype']} {spec['shape']}")
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if header + nbytes != info.file_size:
        raise bad(f"the header promises {nbytes} bytes of data, the file holds "
                  f"{info.file_size - header}")
    if info.compress_type == zipfile.ZIP_STORED:
        if info.compress_size != info.file_size:
            raise bad("stored member of inconsistent size")
    else:  # measure what the member really holds before allocating for it
        with z.open(info) as fh:
            real = 0
            while real <= info.file_size:
                chunk = fh.read(1 << 20)
                if not chunk:
                    break
                real += len(chunk)
        if real != info.file_size:
            raise bad(f"holds {real} bytes, not the {info.file_size} it declares")
    with z.open(info) as fh:
        return np.lib.format.read_array(fh, allow_pickle=False)
