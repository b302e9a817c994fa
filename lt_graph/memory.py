"""How the process asks the kernel for memory: no transparent huge pages for numpy's large arrays.

numpy advises the kernel (``madvise(MADV_HUGEPAGE)``) to back every array of 4 MB and more with
2 MB pages.  Where the kernel's huge-page ``defrag`` policy compacts memory on the page fault for such
regions (``[madvise]``, ``[always]`` or ``[defer+madvise]`` in
``/sys/kernel/mm/transparent_hugepage/defrag``, as on this project's machines), the first touch of
new memory stalls in that compaction: measured 3.2 s for a 256 MB array against 0.12 s with the
advice off (``docs/performance.md``).  A long log's arrays are all new memory, so the advice is
turned off when the policy would stall; ``LT_GRAPH_HUGEPAGES=1`` keeps numpy's default.
"""

from __future__ import annotations

import os

__all__ = ["stalls_on_huge_pages", "configure"]

_DEFRAG = "/sys/kernel/mm/transparent_hugepage/defrag"


def stalls_on_huge_pages(path: str = _DEFRAG) -> bool:
    """Whether the kernel compacts memory on the fault for madvised huge pages (the policy in brackets)."""
    try:
        with open(path) as handle:
            text = handle.read()
    except OSError:
        return False
    chosen = text[text.find("[") + 1:text.find("]")] if "[" in text else ""
    return chosen in ("always", "madvise", "defer+madvise")


def configure() -> bool:
    """Turn numpy's huge-page advice off where it stalls (module docstring); returns whether it is off."""
    if os.environ.get("LT_GRAPH_HUGEPAGES") == "1" or not stalls_on_huge_pages():
        return False
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:  # numpy < 2
        try:
            from numpy.core.multiarray import _set_madvise_hugepage
        except ImportError:
            return False
    _set_madvise_hugepage(False)
    return True
