"""Aggregate morphology from a state: per-aggregate size, mean radius, radius of gyration, the
ensemble fit of N = kf (Rg/a)^Df, and bonded coordination by kind (docs/analysis.md).

Rg is the law's radius of gyration, Rg^2 = (1/N) sum |r_i - r_cm|^2 + a^2 with a the aggregate's
arithmetic mean radius; `rg_point_mass` is the first term alone. Aggregates are made contiguous
along their bonds (`measure.unwrapped_positions`), so they may be wider than the box.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from taichi_dem.measure import unwrapped_positions
from taichi_dem.snapshot import Snapshot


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


class FractalFit(NamedTuple):
    """Df and kf of N = kf (Rg/a)^Df fitted over an ensemble, and the standard error of Df."""

    fractal_dimension: float
    prefactor: float
    fractal_dimension_error: float


def fit_fractal(n: np.ndarray, rg_over_a: np.ndarray) -> FractalFit:
    """Least-squares fit of the fractal law N = kf (Rg/a)^Df over an ensemble, written
    ln(Rg/a) = (ln N - ln kf) / Df: N is exact and Rg/a the quantity that scatters (at a given N
    each aggregate's shape sets its Rg), so Rg is regressed on N, as DLCA studies do (Rg ~
    N^(1/Df)). The other way round, ln N on ln(Rg/a), the scatter attenuates the slope: on a DLCA
    ensemble (20,000 monomers to 100 clusters, N >= 100) it gave Df 1.62-1.72 where this fit
    gives 1.86-2.03. For aggregates that each obey one law exactly (the tunable method) both fits
    agree. The standard error of Df is that of the slope s (residual scatter, n - 2 degrees of
    freedom) over s^2. NaN for all three when the sizes do not span a range to fit over (one
    aggregate size, e.g. a monodisperse table)."""
    x, y = np.log(n), np.log(rg_over_a)
    if len(np.unique(n)) < 2 or np.ptp(y) <= 1e-9 * max(float(np.abs(y).max()), 1.0):
        return FractalFit(float("nan"), float("nan"), float("nan"))
    slope, intercept = np.polyfit(x, y, 1)
    residual = y - (slope * x + intercept)
    dof = max(len(x) - 2, 1)
    slope_error = math.sqrt(float(residual @ residual) / dof / float(((x - x.mean()) ** 2).sum()))
    df = 1.0 / slope
    return FractalFit(float(df), float(np.exp(-intercept * df)), float(slope_error / slope**2))


def coordination(snap: Snapshot) -> dict[str, float]:
    """Mean bonded coordination per particle: total, homogeneous and heterogeneous (c_Het)."""
    b = snap.bonds[snap.bond_intact]
    het = snap.component[b[:, 0]] != snap.component[b[:, 1]]
    n = max(snap.n, 1)
    return {"bonded": 2.0 * len(b) / n, "homogeneous": 2.0 * float((~het).sum()) / n,
            "heterogeneous": 2.0 * float(het.sum()) / n}


def morphology(snap: Snapshot, fractal_dimension: float, prefactor: float) -> tuple[dict[str, np.ndarray], dict]:
    """(table, summary) of the aggregates of a state: `aggregate_table` with Rg/a and the error of
    each aggregate against the target law N = prefactor (Rg/a)^fractal_dimension ("law_error"),
    and the ensemble fits (Rg with and without the a^2 term), bonded coordination and composition."""
    table = aggregate_table(snap)
    rg_a, rgpm_a = table["rg"] / table["a"], table["rg_point_mass"] / table["a"]
    df, kf, df_error = fit_fractal(table["n"], rg_a)
    multi = table["n"] > 1
    df_pm, kf_pm, _ = fit_fractal(table["n"][multi], rgpm_a[multi]) if multi.sum() > 1 else (float("nan"),) * 3
    table = {**table, "rg_over_a": rg_a, "law_error": table["n"] / (prefactor * rg_a**fractal_dimension) - 1.0}
    return table, {
        "aggregates": int(len(table["n"])), "particles": snap.n, "bridges": snap.n_bonds,
        "fit": {"fractal_dimension": df, "fractal_dimension_error": df_error, "prefactor": kf,
                "definition": "least squares of ln(Rg/a) on ln N; Rg^2 = point-mass Rg^2 + a^2, "
                "a = mean radius of the aggregate"},
        "fit_point_mass_rg": {"fractal_dimension": df_pm, "prefactor": kf_pm},
        "coordination": coordination(snap), "fraction_a": float((snap.component == 0).mean()),
        "mean_primary_radius_m": float(snap.radius.mean()), "mean_particles_per_aggregate": float(table["n"].mean()),
    }
