"""``path.csv`` written as the replay goes: a file that is valid CSV with whole rows at every instant.

Formats spec section 3 (columns, number formats of :func:`lt_graph.io.path.write_path`).  The
contract: interrupting the replay (Ctrl-C, SIGTERM) or a crash leaves a valid ``path.csv`` holding
everything emitted so far.  The design, and why it survives ``kill -9``:

1. **Header**: ``path.csv`` is created whole, header only, by a temporary file and a rename
   (:func:`lt_graph.io.atomic.atomic_open`): from then on the name holds a valid (empty) path.
2. **Rows** are appended to that file in ``write()`` calls that never cross a 4 KiB page of
   the file.  Linux copies a write into the page cache one page (folio) at a time and stops
   between pages when a fatal signal (SIGKILL) is pending, so a killed process can leave a
   short write, but only one that ends on a page boundary.  Here every page boundary is also
   a row boundary: when the next row would cross one, the rest of the page is filled with
   newlines first (blank lines, which CSV readers skip: Python's ``csv``, pandas, numpy,
   :func:`lt_graph.io.path.read_path`).  So the file always ends after a whole row.
3. **Durability**: :meth:`PathAppender.flush` writes the pending rows (the replay calls it at
   every smoother update, at least once per second of log time) and ``fsync``s them at most
   once per ``fsync_interval_s`` of log time.  After an OS crash or power loss the rows
   written since the last ``fsync`` may be missing; nothing else is lost.
4. **Close** (normal end, Ctrl-C, SIGTERM, an exception): the rows are flushed and the file
   is rewritten once without the padding blank lines (temporary file, rename).  Only a file
   left by ``kill -9`` or a power loss keeps them.

A write error (disk full) truncates the file back to its last whole row and raises.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_open
from ..io.path import COVARIANCE, HEADER, POSITION, VELOCITY

__all__ = ["PAGE_BYTES", "PathAppender", "format_rows", "path_header"]

PAGE_BYTES = 4096
# the number formats of lt_graph.io.path.write_path (a test checks the bytes agree)
_FORMATS = ("%.7f",) + ("%.10f",) * len(POSITION) + ("%.9f",) * len(VELOCITY) + ("%.6e",) * len(COVARIANCE)
_MODE_FORMAT = "%.6g"
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def path_header(mode_names) -> str:
    """The header line of ``path.csv`` with ``mode_<name>`` columns, newline included."""
    return ",".join(HEADER + tuple(f"mode_{m}" for m in mode_names)) + "\n"


def format_rows(time_s, position_m, velocity_m_s, covariance_m2, modes) -> list[bytes]:
    """Rows of ``path.csv`` as bytes (newline included), in the formats of ``write_path``.

    ``modes``: (n, m) probabilities of the header's mode columns, in their order (m may be 0).
    """
    n = len(time_s)
    if n == 0:
        return []
    upper = np.stack([covariance_m2[:, i, j] for i, j in _UPPER], axis=1)
    parts = [np.asarray(time_s, float)[:, None], position_m, velocity_m_s, upper]
    formats = list(_FORMATS)
    if modes is not None and np.shape(modes)[1]:
        parts.append(modes)
        formats += [_MODE_FORMAT] * np.shape(modes)[1]
    table = np.hstack([np.asarray(p, float) for p in parts])
    if not np.isnan(table).any():  # one template per row (the same bytes as the cells below, faster)
        template = ",".join(formats) + "\n"
        return [(template % tuple(row)).encode("ascii") for row in table.tolist()]
    cells = [np.char.mod(f, table[:, c]) for c, f in enumerate(formats)]
    for c, column in enumerate(cells):
        missing = np.isnan(table[:, c])
        if missing.any():
            column[missing] = ""
    return [(",".join(row) + "\n").encode("ascii") for row in zip(*(c.tolist() for c in cells))]


class PathAppender:
    """An appendable ``path.csv`` (module docstring): ``add`` rows, ``flush`` them, ``close`` at the end."""

    def __init__(self, path: str | os.PathLike, mode_names=(), fsync_interval_s: float = 1.0):
        self.path = Path(path)
        self.header = path_header(mode_names)
        with atomic_open(self.path, "w", encoding="ascii", newline="\n") as handle:
            handle.write(self.header)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        self._offset = os.fstat(self._fd).st_size
        self._pending: list[bytes] = []
        self._fsync_interval = fsync_interval_s
        self._last_fsync_time: float | None = None
        self.rows = 0
        self.padding_bytes = 0

    def add(self, rows: list[bytes]) -> None:
        self._pending.extend(rows)

    def add_epochs(self, time_s, position_m, velocity_m_s, covariance_m2, modes) -> None:
        """Epochs as arrays (:func:`format_rows`' arguments), formatted into pending rows."""
        self.add(format_rows(time_s, position_m, velocity_m_s, covariance_m2, modes))

    def flush(self, log_time_s: float | None = None) -> None:
        """Write the pending rows; ``fsync`` when ``log_time_s`` passed the interval since the last one."""
        if self._fd is None:
            raise ValueError("the path file is closed")
        pending, self._pending = self._pending, []
        done = 0
        try:
            for chunk, count in self._page_chunks(pending):
                self._write(chunk)
                done += count
        finally:
            self.rows += done
            self._pending = pending[done:] + self._pending
        if log_time_s is None or self._last_fsync_time is None or \
                log_time_s - self._last_fsync_time >= self._fsync_interval:
            os.fsync(self._fd)
            self._last_fsync_time = log_time_s

    def _page_chunks(self, rows: list[bytes]):
        """``(bytes, rows in them)``, each inside one page of the file; newlines pad before a row that would cross."""
        position = self._offset
        chunk: list[bytes] = []
        for row in rows:
            room = PAGE_BYTES - position % PAGE_BYTES
            if len(row) > room:
                if chunk:
                    yield b"".join(chunk), len(chunk)
                    chunk = []
                if len(row) > PAGE_BYTES:  # cannot be kept inside one page (not a path.csv row): alone
                    yield row, 1
                    position += len(row)
                    continue
                yield b"\n" * room, 0
                self.padding_bytes += room
                position += room
            chunk.append(row)
            position += len(row)
            if position % PAGE_BYTES == 0:
                yield b"".join(chunk), len(chunk)
                chunk = []
        if chunk:
            yield b"".join(chunk), len(chunk)

    def _write(self, data: bytes) -> None:
        written = 0
        try:
            while written < len(data):
                written += os.write(self._fd, data[written:])
        except OSError:
            os.ftruncate(self._fd, self._offset)  # back to the last whole row
            raise
        self._offset += written

    def close(self, compact: bool = True) -> None:
        """Flush, ``fsync`` and close; ``compact``: rewrite the file without its padding lines."""
        if self._fd is None:
            return
        try:
            self.flush()
        finally:
            os.close(self._fd)
            self._fd = None
        if compact and self.padding_bytes:
            self._compact()

    def _compact(self) -> None:
        with open(self.path, "rb") as source, atomic_open(self.path, "wb") as target:
            for line in source:
                if line != b"\n":
                    target.write(line)
        self.padding_bytes = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
