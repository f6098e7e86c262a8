"""Opening scan files as text: the one place that knows about compression and encodings.

Every format reader goes through :func:`read_lines` (and detection through :func:`read_head`), so
all formats accept the same variations of a text file:

* plain or gzip-compressed, recognised by the gzip magic bytes (not by the ``.gz`` extension);
* UTF-8 with or without a byte-order mark;
* Unix (``\\n``), Windows (``\\r\\n``) or old Mac (``\\r``) line endings.

Problems (missing file, corrupt gzip stream, bytes that are not UTF-8) are raised as
:class:`~wifislam.errors.DataFormatError` naming the file (and the line, for bad bytes).
"""

from __future__ import annotations

import gzip
import zlib
from pathlib import Path

from ...errors import DataFormatError

__all__ = ["GZIP_MAGIC", "HEAD_BYTES", "read_lines", "read_head", "display_name"]

#: The first two bytes of every gzip stream.
GZIP_MAGIC = b"\x1f\x8b"

#: How much of a file format detection looks at.
HEAD_BYTES = 64 * 1024

_BOM = "\ufeff"


def _is_gzip(path: Path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(2) == GZIP_MAGIC


def _read_bytes(path: Path, limit: int | None = None) -> bytes:
    """The (decompressed) bytes of ``path``, at most ``limit`` of them when given."""
    try:
        if path.is_dir():
            raise DataFormatError("is a folder, not a file", path=path)
        if _is_gzip(path):
            with gzip.open(path, "rb") as fh:
                return fh.read() if limit is None else fh.read(limit)
        with open(path, "rb") as fh:
            return fh.read() if limit is None else fh.read(limit)
    except FileNotFoundError:
        raise DataFormatError("no such file", path=path) from None
    except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
        raise DataFormatError(f"corrupt gzip data ({exc})", path=path) from None
    except OSError as exc:
        raise DataFormatError(f"cannot read file ({exc.strerror or exc})", path=path) from None


def _normalise(text: str) -> str:
    if text.startswith(_BOM):
        text = text[1:]
    return text.replace("\r\n", "\n").replace("\r", "\n")


def read_lines(path) -> list[str]:
    """All lines of ``path`` as text, without line endings (line ``k`` is ``lines[k - 1]``)."""
    path = Path(path)
    data = _read_bytes(path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise DataFormatError("not UTF-8 text", path=path, line=line) from None
    text = _normalise(text)
    if text.endswith("\n"):
        text = text[:-1]
    return text.split("\n") if text else []


def read_head(path, size: int = HEAD_BYTES) -> str:
    """The first ``size`` bytes of ``path`` (decompressed), as text for format detection.

    Undecodable bytes are replaced rather than raised: detection only needs to recognise a format,
    and a reader reports the exact problem later.
    """
    path = Path(path)
    return _normalise(_read_bytes(path, size).decode("utf-8", errors="replace"))


def display_name(path) -> str:
    """A trace name for ``path``: the file name without ``.gz`` and without its last suffix."""
    name = Path(path).name
    if name.lower().endswith(".gz"):
        name = name[:-3]
    stem = Path(name).stem
    return stem or name or "trace"
