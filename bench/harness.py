"""Shared by the benchmarks: timing helpers, and what each benchmark reports for ``docs/benchmarks.md``.

A benchmark reports with two functions, both of which print as before:

* :func:`print_table`: a table of figures, the baseline's rows beside ours (same run, same data);
* :func:`note`: a line of text that belongs to the result (the table's caption, the goal and the
  figure measured against it).  Progress lines stay plain ``print`` calls and are not kept.

While :func:`recording` is active (``python -m bench`` wraps every benchmark in it) both also go,
in order, into a :class:`Record`, which :mod:`bench.page` keeps in ``docs/benchmarks.json`` and
renders as ``docs/benchmarks.md``.  Called outside :func:`recording` (a benchmark run as a script,
a test) they only print.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field


def best_time(function: Callable[[], object], repeat: int = 3) -> float:
    """The fastest of ``repeat`` wall-clock runs, in seconds."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def format_cell(cell) -> str:
    """A table cell as printed: floats with three decimals, everything else by ``str``."""
    return f"{cell:.3f}" if isinstance(cell, float) else str(cell)


@dataclass
class Record:
    """What one benchmark reported, in the order it reported it.

    ``items``: ``{"kind": "text", "text": str}`` or ``{"kind": "table", "header": [str], "rows": [[str]]}``
    (cells already formatted as printed, so the page shows the figures the terminal showed).
    """

    items: list[dict] = field(default_factory=list)


_current: Record | None = None


@contextmanager
def recording() -> Iterator[Record]:
    """Collect the :func:`note` and :func:`print_table` calls made inside the block into a new :class:`Record`."""
    global _current
    previous, _current = _current, Record()
    try:
        yield _current
    finally:
        _current = previous


def note(text: str) -> None:
    """Print ``text`` and keep it in the current record (a caption, or a goal with the figure measured)."""
    print(text, flush=True)
    if _current is not None:
        _current.items.append({"kind": "text", "text": text})


def print_table(header: list[str], rows: list[list]) -> None:
    """Print a right-aligned table and keep it in the current record."""
    cells = [list(map(str, header))] + [[format_cell(c) for c in row] for row in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]
    for k, row in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(row, widths)))
        if k == 0:
            print("  ".join("-" * w for w in widths))
    if _current is not None:
        _current.items.append({"kind": "table", "header": cells[0], "rows": cells[1:]})
