"""Contact graph and coordination numbers (docs/analysis.md).

Two particles are in contact when their centre distance is below factor x (R_i + R_j) (nominal
radii; factor 1.01), minimum image in x and y. A contact is bonded when an intact sinter bridge
joins the pair, non-bonded otherwise; homogeneous when both particles belong to the same
component, heterogeneous otherwise (c_Het: contacts to the other component per particle).
Coordination numbers are contacts per particle, averaged over all particles.
"""
import numpy as np
from scipy.spatial import cKDTree

from taichi_dem.measure import is_bonded, minimum_image
from taichi_dem.snapshot import Snapshot

KINDS = ("total", "bonded", "non_bonded", "homogeneous", "heterogeneous")


def pairs_within(snap: Snapshot, factor: float = 1.0, reach: float = 0.0) -> np.ndarray:
    """(M, 2) pairs i < j, sorted, whose centre distance is below factor x (R_i + R_j) + reach
    (m), minimum image in x and y (z open); a periodic k-d tree."""
    if snap.n < 2:
        return np.zeros((0, 2), np.int64)
    p = snap.pos.copy()
    p[:, :2] %= snap.box[:2]
    p[:, 2] -= p[:, 2].min()
    cut = factor * 2.0 * float(snap.radius.max()) + reach
    tree = cKDTree(p, boxsize=[snap.box[0], snap.box[1], p[:, 2].max() + 2.0 * cut])  # z too tall to wrap
    pairs = tree.query_pairs(cut, output_type="ndarray")
    d = minimum_image(p[pairs[:, 1]] - p[pairs[:, 0]], snap.box)
    close = np.linalg.norm(d, axis=1) < factor * (snap.radius[pairs[:, 0]] + snap.radius[pairs[:, 1]]) + reach
    pairs = np.sort(pairs[close], axis=1).astype(np.int64)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def contact_pairs(snap: Snapshot, factor: float = 1.01) -> np.ndarray:
    """(M, 2) contact pairs i < j (centre distance < factor x (R_i + R_j)), sorted."""
    return pairs_within(snap, factor)


def contact_kinds(snap: Snapshot, pairs: np.ndarray) -> dict[str, np.ndarray]:
    """Boolean masks over `pairs`: bonded (an intact bridge joins the pair), non_bonded,
    homogeneous, heterogeneous, and total (all True)."""
    bonded = is_bonded(pairs, snap)
    het = snap.component[pairs[:, 0]] != snap.component[pairs[:, 1]]
    return {"total": np.ones(len(pairs), bool), "bonded": bonded, "non_bonded": ~bonded,
            "homogeneous": ~het, "heterogeneous": het}


def coordination(snap: Snapshot, factor: float = 1.01) -> dict:
    """Mean coordination number of each kind, per-particle counts of each kind, and the bridge
    census (intact, broken)."""
    pairs = contact_pairs(snap, factor)
    kinds = contact_kinds(snap, pairs)
    per_particle = {k: np.bincount(pairs[m].reshape(-1), minlength=snap.n) for k, m in kinds.items()}
    n = max(snap.n, 1)
    return {"contact_factor": factor, "contacts": int(len(pairs)),
            "mean": {k: float(v.sum()) / n for k, v in per_particle.items()},
            "per_particle": per_particle,
            "bridges": {"intact": int(snap.bond_intact.sum()), "broken": int((~snap.bond_intact).sum())}}


def histogram(counts: np.ndarray) -> dict[str, list[int]]:
    """Number of particles with 0, 1, 2, ... contacts."""
    h = np.bincount(counts)
    return {"coordination": list(range(len(h))), "particles": h.tolist()}
