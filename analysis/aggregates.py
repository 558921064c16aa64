"""Aggregate morphology from a state: per-aggregate size, mean radius, radius of gyration, the
ensemble fit of N = kf (Rg/a)^Df, and bonded coordination by kind (DESIGN.md sections 4, 6).

Rg is the law's radius of gyration, Rg^2 = (1/N) sum |r_i - r_cm|^2 + a^2 with a the aggregate's
arithmetic mean radius; `rg_point_mass` is the first term alone. Positions are unwrapped per
aggregate by the minimum image against the aggregate's first particle (an aggregate narrower
than half the box).
"""
from __future__ import annotations

import numpy as np

from taichi_dem.snapshot import Snapshot


def _unwrapped(snap: Snapshot, members: np.ndarray) -> np.ndarray:
    order = np.argsort(snap.aggregate[members], kind="stable")
    idx = members[order]
    agg = snap.aggregate[idx]
    starts = np.flatnonzero(np.concatenate([[True], agg[1:] != agg[:-1]]))
    ref = np.repeat(idx[starts], np.diff(np.concatenate([starts, [len(idx)]])))
    d = snap.pos[idx] - snap.pos[ref]
    d[:, :2] -= snap.box[:2] * np.round(d[:, :2] / snap.box[:2])
    out = np.empty_like(snap.pos)
    out[idx] = snap.pos[ref] + d
    return out


def aggregate_table(snap: Snapshot) -> dict[str, np.ndarray]:
    """Per aggregate id 0..max: n, a (m), rg, rg_point_mass (m), fraction_a, bonds (intact,
    inside the aggregate), het_bonds (between components)."""
    members = np.flatnonzero(snap.aggregate >= 0)
    agg = snap.aggregate[members]
    m = int(agg.max(initial=-1)) + 1
    pos = _unwrapped(snap, members)[members]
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
    """Least-squares fit of ln N = ln kf + Df ln(Rg/a): returns (Df, kf)."""
    df, ln_kf = np.polyfit(np.log(rg_over_a), np.log(n), 1)
    return float(df), float(np.exp(ln_kf))


def coordination(snap: Snapshot) -> dict[str, float]:
    """Mean bonded coordination per particle: total, homogeneous and heterogeneous (c_Het)."""
    b = snap.bonds[snap.bond_intact]
    het = snap.component[b[:, 0]] != snap.component[b[:, 1]]
    n = max(snap.n, 1)
    return {"bonded": 2.0 * len(b) / n, "homogeneous": 2.0 * float((~het).sum()) / n,
            "heterogeneous": 2.0 * float(het.sum()) / n}
