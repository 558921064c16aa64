"""Reuse of Taichi fields between objects of the same kind.

Taichi compiles a kernel once per combination of the fields passed as template arguments, so a
new simulation with freshly allocated fields pays the whole compilation again (about 10 s for
the DEM step). Objects take their fields from this pool by role and shape instead: when an
object is garbage-collected its fields return to the pool, and the next object of the same kind
and capacity gets the same fields, so the compiled kernels are reused. Two live objects never
share a field. A reused field holds its previous contents: owners initialise what they read.
"""
import weakref
from collections import defaultdict

import numpy as np
import taichi as ti

_free: dict[tuple, list] = defaultdict(list)


def field(owner: object, role: str, dtype, shape, n: int | None = None):
    """A scalar (n None) or n-vector field of `dtype` (or a struct field of a `ti.types.struct`
    type) and `shape` for `owner`, reused from the pool when one with this role is free; it
    returns to the pool when `owner` is collected."""
    shape = tuple(shape) if isinstance(shape, (tuple, list)) else (int(shape),)
    key = (role, str(dtype), shape, n)
    free = _free[key]
    f = free.pop() if free else _new(dtype, shape, n)
    weakref.finalize(owner, free.append, f)
    return f


def rounded(size: int) -> int:
    """The power of two at or above `size` (at least 1): capacities that vary a little between
    objects map to one pooled shape."""
    return 1 << max(int(size) - 1, 0).bit_length()


def padded(values, capacity: int, dtype=np.int32) -> np.ndarray:
    """`values` followed by zeros up to `capacity` rows: a host array for a field of that capacity."""
    values = np.asarray(values)
    out = np.zeros((capacity, *values.shape[1:]), dtype=dtype)
    out[: len(values)] = values
    return out


def _new(dtype, shape: tuple, n: int | None):
    if hasattr(dtype, "field"):  # a struct type
        return dtype.field(shape=shape)
    return ti.field(dtype, shape=shape) if n is None else ti.Vector.field(n, dtype, shape=shape)
