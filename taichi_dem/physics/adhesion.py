"""Capillary adhesion of TiO2 nanoparticles (DESIGN.md section 5, Laube et al. 2018): the toroidal
meniscus in equilibrium with the vapour (Kelvin equation), tabulated once per run over the gap
and the effective radius, and read in the kernels by bilinear interpolation.

Geometry of a pair with nominal radii R_1, R_2 (kernel units: nm, forces in ag nm/ps^2):
core radii r_c = R - water_shell; meniscus radii r_k = r_c,k + h_w(RH);
R = 2 r_1 r_2 / (r_1 + r_2) (a wall: R = 2 r_1); D = r - (r_1 + r_2).
For a filling angle beta:

    r_m = (2 R (1 - cos beta) + D) / (2 cos beta),   l_m = R sin beta - r_m (1 - sin beta),
    Kelvin:  ln RH = -lambda_K (1/r_m - 1/l_m),       lambda_K = gamma V_m / (R_gas T),
    F_cap = -pi gamma R sin(beta) [2 sin(beta) + R sin(beta) (1/r_m - 1/l_m)]   (< 0: attraction).

The Kelvin condition has two roots in beta; the meniscus follows the larger one (continuous from
contact); where there is none the meniscus has ruptured and F_cap = 0. gamma is the surface
tension of the size class of the smaller core diameter (4, 6, 8, 10 nm classes), scaled from
TIP3P to real water. The code keeps this value unrounded (0.1335 N/m for the 4 nm class at RH
0.5); the published force tables used it rounded to 0.001 N/m (0.133), which moves the force by
0.2-0.7 %; with the rounded value the equations reproduce those tables to 5e-4
(tests/test_adhesion.py). The table is indexed by the nominal gap s = r - R_1 - R_2 (so D = s +
2 water_shell - 2 h_w) and by R, and holds one slab per surface-tension class.

The solvation force is a closed form and is evaluated in the kernels (`nonbonded.solvation`).
"""

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np
import taichi as ti

from taichi_dem import fieldpool
from taichi_dem.units import Dim, to_kernel

MOLAR_VOLUME = 1.8047731e-5  # m^3/mol, water
GAS_CONSTANT = 8.314462618  # J/(mol K)
TEMPERATURE = 300.0  # K
TIP3P_TO_WATER = 0.072 / 0.04729279  # scale of the TIP3P surface tensions to real water
CLASS_DIAMETERS_NM = (4.0, 6.0, 8.0, 10.0)  # surface-tension classes (core diameter)
CLASS_LIMITS_NM = (5.0, 7.0, 9.0)  # d_c below 5 nm -> class 4 nm, below 7 -> 6, below 9 -> 8
BETA_SAMPLES = 160  # bracketing grid of the filling angle
BISECTIONS = 40


def _table(name: str) -> np.ndarray:
    text = resources.files("taichi_dem").joinpath(f"data/{name}").read_text(encoding="utf-8")
    return np.loadtxt([ln for ln in text.splitlines() if ln and not ln.startswith(("#", "relative", "size"))],
                      delimiter=",", ndmin=2)


@lru_cache(maxsize=None)
def _water_layer_table() -> np.ndarray:
    return _table("water_layer.csv")


@lru_cache(maxsize=None)
def _surface_tension_table() -> np.ndarray:
    return _table("tio2_surface_tension.csv")


def water_layer(rh: float) -> float:
    """Adsorbed water layer thickness h_w (nm) at relative humidity rh (linear in the table)."""
    t = _water_layer_table()
    return float(np.interp(rh, t[:, 0], t[:, 1]))


def surface_tension(class_index: int, rh: float) -> float:
    """Surface tension (N/m, real water) of the meniscus for a surface-tension class at rh."""
    t = _surface_tension_table()
    rows = t[t[:, 0] == CLASS_DIAMETERS_NM[class_index]]
    return float(np.interp(rh, rows[:, 1], rows[:, 2])) * TIP3P_TO_WATER


def size_class(core_diameter_nm):
    """Surface-tension class index (0..3) of a core diameter in nm (arrays allowed)."""
    return np.searchsorted(np.asarray(CLASS_LIMITS_NM), np.asarray(core_diameter_nm), side="right")


def kelvin_length(gamma: float) -> float:
    """lambda_K = gamma V_m / (R_gas T), in nm, for a surface tension in N/m."""
    return gamma * MOLAR_VOLUME / (GAS_CONSTANT * TEMPERATURE) * 1e9


def filling_angle(gap, radius, curvature):
    """Filling angle beta (rad) of the meniscus on the branch continuous from contact, NaN where
    the meniscus has ruptured. gap D and radius R in nm (broadcast), curvature = 1/r_m - 1/l_m
    = -ln(RH)/lambda_K in 1/nm."""
    gap, radius = np.broadcast_arrays(np.asarray(gap, float), np.asarray(radius, float))
    beta = np.linspace(1e-6, 0.5 * np.pi - 1e-6, BETA_SAMPLES)
    g = _kelvin_residual(beta[:, None], gap.reshape(1, -1), radius.reshape(1, -1), curvature)
    change = np.isfinite(g[:-1]) & np.isfinite(g[1:]) & (np.sign(g[:-1]) != np.sign(g[1:]))
    has_root = change.any(axis=0)
    last = BETA_SAMPLES - 2 - np.argmax(change[::-1], axis=0)  # largest bracketing interval
    lo, hi = beta[last], beta[last + 1]
    flat_gap, flat_r = gap.reshape(-1), radius.reshape(-1)
    g_lo = _kelvin_residual(lo, flat_gap, flat_r, curvature)
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        g_mid = _kelvin_residual(mid, flat_gap, flat_r, curvature)
        same = np.sign(g_mid) == np.sign(g_lo)
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
        g_lo = np.where(same, g_mid, g_lo)
    return np.where(has_root, 0.5 * (lo + hi), np.nan).reshape(gap.shape)


def _kelvin_residual(beta, gap, radius, curvature):
    """1/r_m - 1/l_m - curvature; NaN where the meniscus geometry is impossible (r_m or l_m <= 0)."""
    c, s = np.cos(beta), np.sin(beta)
    r_m = (2.0 * radius * (1.0 - c) + gap) / (2.0 * c)
    l_m = radius * s - r_m * (1.0 - s)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = 1.0 / r_m - 1.0 / l_m - curvature
    return np.where((r_m > 0) & (l_m > 0), g, np.nan)


def capillary_force(gap, radius, gamma: float, rh: float):
    """Capillary force in nN (negative: attraction) for meniscus gap D and radius R in nm,
    surface tension gamma in N/m, relative humidity rh; 0 where the meniscus has ruptured."""
    curvature = -np.log(rh) / kelvin_length(gamma)
    beta = filling_angle(gap, radius, curvature)
    radius = np.broadcast_to(np.asarray(radius, float), beta.shape)
    force = -np.pi * gamma * radius * np.sin(beta) ** 2 * (2.0 + radius * curvature)  # N/m x nm = nN
    return np.where(np.isnan(beta), 0.0, force)


@dataclass(frozen=True)
class CapillaryGrid:
    """Axes of the capillary table (kernel units): gap s from s_lo in steps ds (ns nodes), meniscus
    radius R from r_lo in steps dr (nr nodes); `range` is the largest gap with a meniscus."""

    s_lo: float
    ds: float
    ns: int
    r_lo: float
    dr: float
    nr: int
    range: float


class CapillaryTable:
    """F_cap over (class, R, s) in kernel force units, as a Taichi field `values`."""

    def __init__(self, radii_nm: np.ndarray, rh: float, water_shell_nm: float, gap_step_nm: float,
                 radius_nodes: int, walls: bool = True):
        radii_nm = np.asarray(radii_nm, float)
        self.rh = float(rh)
        self.water = water_layer(rh)
        self.water_shell = float(water_shell_nm)
        r_w = radii_nm - self.water_shell + self.water
        r_lo, r_hi = float(r_w.min()), float(2.0 * r_w.max() if walls else r_w.max())
        r_hi = max(r_hi, r_lo * (1 + 1e-9) + 1e-9)
        radius = np.linspace(r_lo, r_hi, radius_nodes)
        self.gammas = np.array([surface_tension(c, rh) for c in range(len(CLASS_DIAMETERS_NM))])
        s_lo = -2.0 * self.water_shell  # cores touching; closer gaps read the first column
        offset = 2.0 * self.water_shell - 2.0 * self.water  # D = s + offset
        s_max = self._rupture_gap(r_hi, offset) + 4 * gap_step_nm
        ns = int(np.ceil((s_max - s_lo) / gap_step_nm)) + 1
        gaps = s_lo + gap_step_nm * np.arange(ns)
        values = np.stack([capillary_force(gaps[None, :] + offset, radius[:, None], g, rh) for g in self.gammas])
        nonzero = np.nonzero(values.any(axis=(0, 1)))[0]
        reach = float(gaps[nonzero[-1] + 1]) if len(nonzero) else 0.0
        self.grid = CapillaryGrid(s_lo, gap_step_nm, ns, r_lo, float(radius[1] - radius[0]), radius_nodes, reach)
        self.values_np = to_kernel(values * 1e-9, Dim.FORCE)
        padded = np.zeros((*values.shape[:2], fieldpool.rounded(ns)))  # a pooled shape (fieldpool)
        padded[:, :, :ns] = self.values_np
        self.values = fieldpool.field(self, "capillary.values", ti.f64, padded.shape)
        self.values.from_numpy(padded)

    def _rupture_gap(self, radius: float, offset: float) -> float:
        """Largest nominal gap s (nm) with a meniscus for the largest radius, over the classes,
        by bisection on the rupture."""
        lo, hi = np.full(len(self.gammas), -2.0 * self.water_shell), np.full(len(self.gammas), 20.0)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            bridged = np.array([capillary_force(m + offset, radius, g, self.rh) < 0 for m, g in zip(mid, self.gammas)])
            lo, hi = np.where(bridged, mid, lo), np.where(bridged, hi, mid)
        return float(hi.max())


@ti.func
def capillary(values: ti.template(), grid: ti.template(), s, r_w, cls: ti.i32):
    """F_cap (kernel force units, < 0 attraction) at nominal gap s (nm) and meniscus radius r_w
    (nm) for surface-tension class cls, bilinear in the table; gaps below the table read its
    first column, gaps beyond the rupture give 0. `grid` is a struct with the CapillaryGrid axes."""
    fs = ti.max((s - grid.s_lo) / grid.ds, 0.0)
    fr = ti.min(ti.max((r_w - grid.r_lo) / grid.dr, 0.0), grid.nr - 1.000001)
    f = 0.0
    if fs < grid.ns - 1:
        i_s = ti.cast(ti.floor(fs), ti.i32)
        i_r = ti.cast(ti.floor(fr), ti.i32)
        ws, wr = fs - i_s, fr - i_r
        f = (1 - wr) * ((1 - ws) * values[cls, i_r, i_s] + ws * values[cls, i_r, i_s + 1]) + \
            wr * ((1 - ws) * values[cls, i_r + 1, i_s] + ws * values[cls, i_r + 1, i_s + 1])
    return f
