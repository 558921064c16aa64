"""Aggregate morphology from a state: per-aggregate size, mean radius, radius of gyration, the
ensemble fit of N = kf (Rg/a)^Df, and bonded coordination by kind (docs/analysis.md).

Rg is the law's radius of gyration, Rg^2 = (1/N) sum |r_i - r_cm|^2 + a^2 with a the aggregate's
arithmetic mean radius; `rg_point_mass` is the first term alone. Aggregates are made contiguous
along their bonds (`unwrapped_positions`), so they may be wider than the box.
"""
from __future__ import annotations

import numpy as np

from taichi_dem.snapshot import Snapshot


def unwrapped_positions(snap: Snapshot) -> np.ndarray:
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
            d = pos[dst] - pos[src]
            d[:, :2] -= box * np.round(d[:, :2] / box)
            pos[dst] = pos[src] + d
            placed[dst] = True
        bonds = bonds[~(placed[bonds[:, 0]] & placed[bonds[:, 1]])]
    return pos


def aggregate_table(snap: Snapshot) -> dict[str, np.ndarray]:
    """Per aggregate id 0..max: n, a (m), rg, rg_point_mass (m), fraction_a, bonds (intact,
    inside the aggregate), het_bonds (between components)."""
    members = np.flatnonzero(snap.aggregate >= 0)
    agg = snap.aggregate[members]
    m = int(agg.max(initial=-1)) + 1
    pos = unwrapped_positions(snap)[members]
    n = np.bincount(agg, minlength=m).astype(np.int64)
    a = np.bincount(agg, snap.radius[members], minlength=m) / np.maximum(n, 1)
    cm = np.stack([np.bincount(agg, pos[:, k], minlength=m) for k in range(3)], axis=1) / np.maximum(n, 1)[:, None]
    pm = np.bincount(agg, ((pos - cm[agg]) ** 2).sum(axis=1), minlength=m) / np.maximum(n, 1)
    frac_a = np.bincount(agg, (snap.component[members] == 0).astype(float), minlength=m) / np.maximum(n, 1)
    b = snap.bonds[snap.bond_intact]
    same = (snap.aggregate[b[:, 0]] == snap.aggregate[b[:, 1]]) & (snap.aggregate[b[:, 0]] >= 0)
    b = b[same]
    het = snap.component[b[:, 0]] != snap.component[b[:, 1]]
    bonds = np.bincount(snap.aggregate[b[:, 0]], minlength=m)
    het_bonds = np.bincount(snap.aggregate[b[het, 0]], minlength=m)
    return {"n": n, "a": a, "rg": np.sqrt(pm + a**2), "rg_point_mass": np.sqrt(pm), "fraction_a": frac_a,
            "bonds": bonds, "het_bonds": het_bonds}


def fit_fractal(n: np.ndarray, rg_over_a: np.ndarray) -> tuple[float, float]:
    """Least-squares fit of ln N = ln kf + Df ln(Rg/a): returns (Df, kf); NaN for both when
    the sizes do not span a range to fit over (one aggregate size, e.g. a monodisperse table)."""
    x, y = np.log(rg_over_a), np.log(n)
    if len(np.unique(n)) < 2 or np.ptp(x) <= 1e-9 * max(float(np.abs(x).max()), 1.0):
        return float("nan"), float("nan")
    df, ln_kf = np.polyfit(x, y, 1)
    return float(df), float(np.exp(ln_kf))


def coordination(snap: Snapshot) -> dict[str, float]:
    """Mean bonded coordination per particle: total, homogeneous and heterogeneous (c_Het)."""
    b = snap.bonds[snap.bond_intact]
    het = snap.component[b[:, 0]] != snap.component[b[:, 1]]
    n = max(snap.n, 1)
    return {"bonded": 2.0 * len(b) / n, "homogeneous": 2.0 * float((~het).sum()) / n,
            "heterogeneous": 2.0 * float(het.sum()) / n}
