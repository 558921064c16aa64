"""Fresh analysis grids in 4 KiB pages.

numpy advises the kernel to back every large array with transparent huge pages (madvise). Where
the kernel then compacts memory on the first touch of such an array (THP defrag "madvise", the
default of many Linux distributions), touching a fresh 64 MB array took 0.04-0.14 s on our 2-core
benchmark machine against 0.023 s in 4 KiB pages. The grids of the distance transform and the
covering are touched once, by passes that gained nothing measurable from huge pages (the strided
x lines of the distance transform included), so they are allocated without the advice.
"""
import contextlib

try:
    from numpy._core.multiarray import _set_madvise_hugepage
except ImportError:
    try:  # numpy < 2
        from numpy.core.multiarray import _set_madvise_hugepage
    except ImportError:  # a numpy without the switch gives no advice to turn off
        def _set_madvise_hugepage(enabled: bool) -> bool:
            return False


@contextlib.contextmanager
def small_pages():
    """Arrays allocated within (or within a function it decorates) come without numpy's huge-page
    advice; the setting before is restored on exit."""
    previous = _set_madvise_hugepage(False)
    try:
        yield
    finally:
        _set_madvise_hugepage(previous)
