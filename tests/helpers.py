"""Shared test helpers (not fixtures)."""
import numpy as np

from taichi_dem.snapshot import Snapshot


def make_snapshot(n=20, m=5, seed=0):
    rng = np.random.default_rng(seed)
    bonds = np.sort(rng.choice(n, size=(m, 2), replace=True), axis=1)
    bonds[:, 1] = np.where(bonds[:, 0] == bonds[:, 1], (bonds[:, 0] + 1) % n, bonds[:, 1])
    return Snapshot(pos=rng.uniform(0, 1e-7, (n, 3)), radius=rng.uniform(2e-9, 5e-9, n),
                    box=[1e-7, 1e-7, 1e-7], vel=rng.normal(size=(n, 3)), omega=rng.normal(size=(n, 3)) * 1e9,
                    component=rng.integers(0, 2, n), aggregate=rng.integers(-1, 4, n),
                    cluster=rng.integers(-1, 9, n), bonds=bonds,
                    bond_intact=rng.uniform(size=m) > 0.3, bond_r=rng.uniform(1e-9, 2e-9, m), plate_z=9e-8,
                    meta={"stage": "test", "step": 12})


def assert_aggregates_connected(snap: Snapshot) -> None:
    """Every aggregate of `snap` is one connected component of its bond graph."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(snap.n_bonds), (snap.bonds[:, 0], snap.bonds[:, 1])), shape=(snap.n, snap.n))
    n_comp, label = connected_components(g, directed=False)
    assert n_comp == snap.aggregate.max() + 1
    pairs = np.unique(np.stack([snap.aggregate, label], axis=1), axis=0)
    assert len(pairs) == n_comp  # one component per aggregate
