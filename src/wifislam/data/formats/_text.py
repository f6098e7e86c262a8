"""Opening scan files as text: the one place that knows about compression, encodings and pipes.

Every format reader goes through :func:`iter_lines` (and detection through :func:`read_head`), so
all formats accept the same variations of a text file:

* plain or gzip-compressed, recognised by the gzip magic bytes (not by the ``.gz`` extension);
* UTF-8 with or without a byte-order mark;
* Unix (``\\n``), Windows (``\\r\\n``) or old Mac (``\\r``) line endings;
* a regular file, or a pipe, FIFO or ``/dev/stdin`` (read once: see :func:`reading_session`).

Reading is **streamed**: the text is decompressed and split in chunks of :data:`CHUNK_BYTES`, so
the memory a reader needs is that of what it keeps from the lines, not that of the file. Limits
that stop hostile or broken input early, each raised as a
:class:`~wifislam.errors.DataFormatError` naming the file (and line):

* a line longer than :data:`MAX_LINE_BYTES`;
* more bytes of blank (whitespace-only) lines than :data:`BLANK_ALLOWANCE_BYTES` plus the bytes of
  the non-blank lines read so far (blank lines carry no data);
* a gzip stream that decompresses to more than :data:`MAX_GZIP_RATIO` times its compressed size
  once past :data:`GZIP_RATIO_FLOOR_BYTES` (text logs compress 3-10 times; a decompression bomb
  ~1000 times);
* a pipe delivering more than :data:`MAX_PIPE_BYTES`.

A last line without a line ending is checked against the lines before it (see
:func:`looks_cut`): one that looks cut short mid-line (where ``-90`` may have become ``-9``) is
dropped with a warning naming the file and the line; one that looks complete is read. Other problems (missing file,
corrupt gzip stream, bytes that are not UTF-8) are errors naming the file (and the line, for bad
bytes).
"""

from __future__ import annotations

import collections
import contextlib
import gzip
import os
import stat
import tempfile
import threading
import warnings
import zlib
from pathlib import Path
from typing import IO, Iterator

from ...errors import DataFormatError

__all__ = ["GZIP_MAGIC", "HEAD_BYTES", "CHUNK_BYTES", "MAX_LINE_BYTES", "BLANK_ALLOWANCE_BYTES",
           "MAX_GZIP_RATIO", "GZIP_RATIO_FLOOR_BYTES", "MAX_PIPE_BYTES", "iter_lines",
           "read_head", "reading_session", "looks_cut", "display_name"]

#: The first two bytes of every gzip stream.
GZIP_MAGIC = b"\x1f\x8b"

#: How much of a file format detection looks at.
HEAD_BYTES = 64 * 1024

#: How many (decompressed) bytes are read and split at a time.
CHUNK_BYTES = 1 << 20

#: The longest line accepted (bytes); a wide CSV row of 2,000 APs is about 16 KiB.
MAX_LINE_BYTES = 4 << 20

#: Bytes of blank lines accepted beyond the bytes of the non-blank lines.
BLANK_ALLOWANCE_BYTES = 1 << 20

#: The largest decompressed / compressed size ratio of a gzip file (past the floor below).
MAX_GZIP_RATIO = 100

#: Decompressed bytes below which a gzip file is never refused for its ratio.
GZIP_RATIO_FLOOR_BYTES = 4 << 20

#: The most bytes read from a pipe or FIFO (they are kept in a temporary file, see
#: :func:`reading_session`).
MAX_PIPE_BYTES = 4 << 30

#: Bytes of a pipe's copy kept in memory before it moves to a temporary file on disk.
SPOOL_MEMORY_BYTES = 8 << 20

_BOM = b"\xef\xbb\xbf"

_session = threading.local()


# ---------------------------------------------------------------------------- sources
class _SpoolReader:
    """A read-only view of a spooled copy with its own position (several may be open)."""

    def __init__(self, spool, lock: threading.Lock):
        self._spool, self._lock, self._pos = spool, lock, 0

    def read(self, n: int = -1) -> bytes:
        with self._lock:
            self._spool.seek(self._pos)
            data = self._spool.read(n)
        self._pos += len(data)
        return data

    def seek(self, pos: int) -> None:
        self._pos = pos

    def readable(self) -> bool:
        return True

    def close(self) -> None:
        pass


class _Spool:
    """The bytes of a pipe, read once into memory (up to :data:`SPOOL_MEMORY_BYTES`) or a
    temporary file."""

    def __init__(self, path: Path):
        self.file = tempfile.SpooledTemporaryFile(max_size=SPOOL_MEMORY_BYTES)
        self.lock = threading.Lock()
        with open(path, "rb") as source:
            while True:
                chunk = source.read(CHUNK_BYTES)
                if not chunk:
                    break
                self.file.write(chunk)
                if self.file.tell() > MAX_PIPE_BYTES:
                    self.file.close()
                    raise DataFormatError(f"the pipe delivers more than {MAX_PIPE_BYTES >> 30} "
                                          "GiB; save it to a file first", path=path)
        self.size = self.file.tell()

    def reader(self) -> _SpoolReader:
        return _SpoolReader(self.file, self.lock)

    def close(self) -> None:
        self.file.close()


@contextlib.contextmanager
def reading_session():
    """Within this context, a pipe, FIFO or ``/dev/stdin`` is read **once**: the first time a
    reader opens it, its bytes go into a temporary copy (memory, then disk), which format
    detection and the reader then share; the copy is dropped when the outermost session ends.
    Outside a session every opening of a pipe reads it afresh (so only the first one sees data).
    Regular files are opened directly either way."""
    if getattr(_session, "spools", None) is not None:
        yield
        return
    _session.spools = {}
    try:
        yield
    finally:
        spools, _session.spools = _session.spools, None
        for spool in spools.values():
            spool.close()


def _open_raw(path: Path) -> tuple[IO[bytes], int]:
    """The file's raw (possibly compressed) bytes as a binary stream, and their count."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise DataFormatError("no such file", path=path) from None
    if stat.S_ISDIR(st.st_mode):
        raise DataFormatError("is a folder, not a file", path=path)
    if stat.S_ISREG(st.st_mode):
        return open(path, "rb"), st.st_size
    spools = getattr(_session, "spools", None)
    key = str(path)
    spool = spools.get(key) if spools is not None else None
    if spool is None:
        spool = _Spool(path)
        if spools is not None:
            spools[key] = spool
    return spool.reader(), spool.size


class _Decompressed:
    """The decompressed bytes of a gzip stream, refused past the ratio limit."""

    def __init__(self, path: Path, raw: IO[bytes], compressed: int):
        self._path = path
        self._gzip = gzip.GzipFile(fileobj=raw, mode="rb")
        self._limit = max(GZIP_RATIO_FLOOR_BYTES, MAX_GZIP_RATIO * compressed)
        self._compressed = compressed
        self._total = 0

    def read(self, n: int) -> bytes:
        data = self._gzip.read(n)
        self._total += len(data)
        if self._total > self._limit:
            raise DataFormatError(
                f"the gzip data decompresses to more than {MAX_GZIP_RATIO} times its size "
                f"({self._total / 2**20:.0f} MiB from {self._compressed / 1024:.0f} KiB so far): "
                "a decompression bomb, not a scan file", path=self._path)
        return data


@contextlib.contextmanager
def _open_bytes(path: Path):
    """A ``read(n)`` source of the file's decompressed bytes; errors become DataFormatError."""
    raw = None
    try:
        raw, size = _open_raw(path)
        magic = raw.read(2)
        raw.seek(0)
        yield _Decompressed(path, raw, size) if magic == GZIP_MAGIC else raw
    except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
        raise DataFormatError(f"corrupt gzip data ({exc})", path=path) from None
    except OSError as exc:
        raise DataFormatError(f"cannot read file ({exc.strerror or exc})", path=path) from None
    finally:
        if raw is not None:
            raw.close()


# ---------------------------------------------------------------------------- lines
def iter_lines(path) -> Iterator[tuple[int, str]]:
    """``(line number, text)`` of every non-blank line of ``path``, in order, without its line
    ending (numbers count every line, blank ones included, from 1). See the module docstring for
    the limits; an unfinished last line is dropped with a warning."""
    path = Path(path)
    with _open_bytes(path) as source:
        yield from _split(path, source)


def _split(path: Path, source) -> Iterator[tuple[int, str]]:
    number = 0  # lines completed so far
    carry = b""  # the unfinished line (and a held '\r') from the previous chunk
    blank = data = 0
    started = False
    recent: collections.deque = collections.deque(maxlen=_RECENT_LINES)
    while True:
        chunk = source.read(CHUNK_BYTES)
        buf = carry + chunk
        if not started:
            if chunk and len(buf) < len(_BOM):
                carry = buf
                continue
            if buf.startswith(_BOM):
                buf = buf[len(_BOM):]
            started = True
        hold = b""
        if chunk and buf.endswith(b"\r"):  # may be the first half of '\r\n'
            buf, hold = buf[:-1], b"\r"
        buf = buf.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
        cut = buf.rfind(b"\n") + 1
        complete, carry = buf[:cut], buf[cut:] + hold
        if len(carry) > MAX_LINE_BYTES:
            raise DataFormatError(f"line longer than {MAX_LINE_BYTES >> 20} MiB: not a scan file",
                                  path=path, line=number + complete.count(b"\n") + 1)
        if complete:
            try:
                text = complete.decode("utf-8")
            except UnicodeDecodeError as exc:
                line = number + complete[: exc.start].count(b"\n") + 1
                raise DataFormatError("not UTF-8 text", path=path, line=line) from None
            lines = text.split("\n")
            lines.pop()  # the empty text after the last '\n'
            for line in lines:
                number += 1
                if not line or line.isspace():
                    blank += len(line) + 1
                else:
                    data += len(line) + 1
                    yield number, line
            recent.extend(lines[-_RECENT_LINES:])
            if blank > data + BLANK_ALLOWANCE_BYTES:
                raise DataFormatError(
                    f"{blank / 2**20:.1f} MiB of blank lines up to here against "
                    f"{data / 2**20:.1f} MiB of data: not a scan file (a decompression bomb?)",
                    path=path, line=number)
        if not chunk:
            break
    if carry.strip():
        try:
            last = carry.decode("utf-8")
        except UnicodeDecodeError:
            last = None  # cut inside a multi-byte character
        reason = "its bytes are not UTF-8" if last is None else looks_cut(last, recent)
        if reason is None:
            yield number + 1, last
        else:
            warnings.warn(f"{path}: line {number + 1}, the last line, does not end in a newline "
                          f"and {reason}: the file looks cut short mid-line, so that line was "
                          "dropped", stacklevel=3)


#: How many lines before an unfinished last line :func:`looks_cut` compares it with.
_RECENT_LINES = 1024


def _fields(line: str) -> list[str]:
    for sep in ("\t", ";", ","):
        if sep in line:
            return line.strip().split(sep)
    return line.split()


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def looks_cut(last: str, before) -> str | None:
    """Why the unfinished last line ``last`` looks cut short, or None when it looks complete.

    ``before``: the lines before it (the last :data:`_RECENT_LINES`). The line is split into
    fields (at tabs, semicolons, commas or else blanks) and its *shape* is which fields are
    numbers. It looks cut when no earlier line has its shape (a field is missing, or the last
    field is a fragment such as ``-``), or when its last field is shorter than the last field of
    every earlier line of its shape (``-9`` where the lines before end in ``-90``, ``-62``...).
    """
    fields = _fields(last)
    shape = [_is_number(f) for f in fields]
    lengths = [len(f[-1]) for f in map(_fields, before)
               if f and len(f) == len(fields) and [_is_number(x) for x in f] == shape]
    if not lengths:
        return "no line before it has its fields"
    if len(fields[-1]) < min(lengths):
        return (f"its last field {fields[-1]!r} is shorter than that of every line before it "
                "with its fields")
    return None


def read_head(path, size: int = HEAD_BYTES) -> str:
    """The first ``size`` bytes of ``path`` (decompressed), as text for format detection.

    Undecodable bytes are replaced rather than raised: detection only needs to recognise a format,
    and a reader reports the exact problem later.
    """
    path = Path(path)
    with _open_bytes(path) as source:
        data = b""
        while len(data) < size:
            chunk = source.read(size - len(data))
            if not chunk:
                break
            data += chunk
    if data.startswith(_BOM):
        data = data[len(_BOM):]
    text = data.decode("utf-8", errors="replace")
    return text.replace("\r\n", "\n").replace("\r", "\n")


def display_name(path) -> str:
    """A trace name for ``path``: the file name without ``.gz`` and without its last suffix."""
    name = Path(path).name
    if name.lower().endswith(".gz"):
        name = name[:-3]
    stem = Path(name).stem
    return stem or name or "trace"
