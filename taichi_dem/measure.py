"""Measures of a particle state that the engine, generation and analysis share (numpy): the
minimum-image separation in the laterally periodic box, aggregates made contiguous, the bonds'
rest lengths and the film height."""
import numpy as np


def minimum_image(d: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Separations d (..., 3) folded to the nearest periodic image in x and y (box: the box size,
    at least its x and y), in d's unit; z is not periodic. Returns a new array."""
    out = np.array(d, dtype=np.float64, copy=True)
    lateral = np.asarray(box, dtype=np.float64)[:2]
    out[..., :2] -= lateral * np.round(out[..., :2] / lateral)
    return out


def is_bonded(pairs: np.ndarray, snap) -> np.ndarray:
    """Whether an intact bond of the Snapshot joins each pair (rows i < j), by one int64 key
    i n + j per pair."""
    bonds = np.sort(snap.bonds[snap.bond_intact], axis=1).astype(np.int64)
    return np.isin(pairs[:, 0].astype(np.int64) * snap.n + pairs[:, 1], bonds[:, 0] * snap.n + bonds[:, 1])


def film_height(pos: np.ndarray, radius: np.ndarray, quantile: float = 0.99) -> float:
    """The given quantile of the particle tops z + R (the unit of pos and radius)."""
    return float(np.quantile(pos[:, 2] + radius, quantile))


def film_extent(pos: np.ndarray, radius: np.ndarray) -> float:
    """The film's whole extent along z, max(z + R) - min(z - R) (the unit of pos and radius)."""
    return float(np.max(pos[:, 2] + radius) - np.min(pos[:, 2] - radius))


def bond_vectors(snap) -> tuple[np.ndarray, np.ndarray]:
    """(d, L0) of every bond of a Snapshot (m): the minimum-image vector from bonds[:, 0] to
    bonds[:, 1] and the rest length, the stored `bond_length0` or, where it is NaN, |d|."""
    d = minimum_image(snap.pos[snap.bonds[:, 1]] - snap.pos[snap.bonds[:, 0]], snap.box)
    length0 = np.where(np.isfinite(snap.bond_length0), snap.bond_length0, np.linalg.norm(d, axis=1))
    return d, length0


def unwrapped_positions(snap) -> np.ndarray:
    """Positions with every aggregate made contiguous: walking its bonds from its first particle,
    each bonded neighbour is put at the minimum image (x, y) of its partner. Vectorised over
    bonds, one pass per level of the bond graph; particles without bonds keep their position."""
    pos = snap.pos.copy()
    bonds = snap.bonds[(snap.aggregate[snap.bonds[:, 0]] == snap.aggregate[snap.bonds[:, 1]])
                       & (snap.aggregate[snap.bonds[:, 0]] >= 0)] if snap.n_bonds else np.zeros((0, 2), int)
    placed = np.zeros(snap.n, bool)
    first = np.unique(snap.aggregate, return_index=True)[1]
    placed[first] = True
    placed[np.bincount(bonds.reshape(-1), minlength=snap.n) == 0] = True
    box = snap.box[:2]
    while len(bonds):
        forward = placed[bonds[:, 0]] & ~placed[bonds[:, 1]]
        backward = placed[bonds[:, 1]] & ~placed[bonds[:, 0]]
        if not (forward.any() or backward.any()):
            break
        for src, dst in ((bonds[forward, 0], bonds[forward, 1]), (bonds[backward, 1], bonds[backward, 0])):
            dst, keep = np.unique(dst, return_index=True)
            src = src[keep]
            d = minimum_image(pos[dst] - pos[src], box)
            pos[dst] = pos[src] + d
            placed[dst] = True
        bonds = bonds[~(placed[bonds[:, 0]] & placed[bonds[:, 1]])]
    return pos
