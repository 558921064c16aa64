"""Contact history: the tangential displacement `xi` (nm) and the rolling rotation `theta` (rad)
of every listed pair, kept across neighbour-list rebuilds by matching pairs (i, j) (the list is
sorted by (i, j), so the old entry of a pair is found by binary search in the old row of i). Pairs
that are new start at zero.
"""
import taichi as ti

from taichi_dem import fieldpool
from taichi_dem.backend import active_backend
from taichi_dem.neighbors import NeighborList, find_pair


@ti.kernel
def _save(n_pairs: ti.i32, n: ti.i32, pairs: ti.template(), row_start: ti.template(), xi: ti.template(),
          old_pairs: ti.template(), old_row_start: ti.template(), old_xi: ti.template()):
    for p in range(n_pairs):
        old_pairs[p] = pairs[p]
        old_xi[p] = xi[p]
    for i in range(n + 1):
        old_row_start[i] = row_start[i]


@ti.kernel
def _remap(n_pairs: ti.i32, n_old: ti.i32, pairs: ti.template(), xi: ti.template(), old_pairs: ti.template(),
           old_row_start: ti.template(), old_xi: ti.template()):
    for p in range(n_pairs):
        i, j = pairs[p][0], pairs[p][1]
        value = ti.Vector([0.0, 0.0, 0.0])
        if i < n_old:
            q = find_pair(old_pairs, old_row_start, i, j)
            if q >= 0:
                value = old_xi[q]
        xi[p] = value


class ContactHistory:
    """Per pair p of the current neighbour list: `xi[p]`, the tangential displacement (vec3, nm),
    and `theta[p]`, the rolling rotation (vec3, rad)."""

    names = ("xi", "theta")

    def __init__(self, nlist: NeighborList):
        self.capacity = nlist.capacity
        for name in self.names:
            setattr(self, name, self._pair_field(name, nlist.pair_capacity))
            getattr(self, name).fill(0)
            setattr(self, f"old_{name}", self._pair_field(f"old_{name}", nlist.pair_capacity))
        self.old_pairs = fieldpool.field(self, "history.old_pairs", ti.i32, nlist.pair_capacity, 2)
        self.old_row_start = fieldpool.field(self, "history.old_row_start", ti.i32, nlist.capacity + 1)
        self.n_old = 0

    def _pair_field(self, role: str, capacity: int):
        return fieldpool.field(self, f"history.{role}", active_backend().real, capacity, 3)

    def save(self, nlist: NeighborList) -> None:
        """Copy the histories and the pairs of the current list before it is rebuilt."""
        for name in self.names:
            _save(nlist.n_pairs, nlist.n, nlist.pairs, nlist.row_start, getattr(self, name), self.old_pairs,
                  self.old_row_start, getattr(self, f"old_{name}"))
        self.n_old = nlist.n

    def remap(self, nlist: NeighborList) -> None:
        """Histories of the rebuilt list: saved values for pairs that were listed, zero for new
        ones. Follows a re-allocation of the list's pair buffer (the saved copy is read first)."""
        for name in self.names:
            if getattr(self, name).shape[0] != nlist.pair_capacity:
                setattr(self, name, self._pair_field(name, nlist.pair_capacity))
            _remap(nlist.n_pairs, self.n_old, nlist.pairs, getattr(self, name), self.old_pairs, self.old_row_start,
                   getattr(self, f"old_{name}"))
        if self.old_pairs.shape[0] != nlist.pair_capacity:
            for name in self.names:
                setattr(self, f"old_{name}", self._pair_field(f"old_{name}", nlist.pair_capacity))
            self.old_pairs = fieldpool.field(self, "history.old_pairs", ti.i32, nlist.pair_capacity, 2)
