"""Capillary adhesion of TiO2 nanoparticles (docs/models/capillary.md, Laube et al. 2018): the toroidal
meniscus in equilibrium with the vapour (Kelvin equation), tabulated once per run over the gap
and the effective radius, and read in the kernels by rupture-aligned interpolation
(`CapillaryTable`, docs/capillary_table.md).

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
(tests/physics/test_adhesion.py). The table is indexed by R (log-spaced nodes) and, at each, by the
nominal gap s = r - R_1 - R_2 (so D = s + 2 water_shell - 2 h_w) as a fraction of the way from
touching cores to that radius's rupture gap, and holds one slab per surface-tension class.

The law's keys (relative humidity, table resolution) are one value for the run: the meniscus is
water, and its surface tension depends on the size class, not on the component.
"""

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

from typing import Annotated

import numpy as np
import taichi as ti
from pydantic import Field, StrictBool, model_validator

from taichi_dem import fieldpool
from taichi_dem.array_cache import cached_arrays
from taichi_dem.physics.law import Key
from taichi_dem.quantity import Length, Section
from taichi_dem.units import Dim, to_kernel

NAME = "capillary"
BIT = 1
KEYS = (Key("relative_humidity", Dim.DIMENSIONLESS, "run", table=False),
        Key("table_gap_step", Dim.LENGTH, "run", table=False),
        Key("table_radius_nodes", Dim.DIMENSIONLESS, "run", table=False))
# A dry contact (relative_humidity = 0, capillary off) still calibrates k_n from the meniscus
# force at contact (hertz.repulsion_stiffness), which is the same at every humidity of the flat
# start of the data tables (surface tension and water layer constant up to RH 0.12); it is taken
# at this humidity, the dry limit.
DRY_CALIBRATION_RH = 0.01
GridT = ti.types.struct(s_lo=ti.f64, ns=ti.i32, r_lo=ti.f64, dlogr=ti.f64, nr=ti.i32)  # CapillaryGrid in a kernel

MOLAR_VOLUME = 1.8047731e-5  # m^3/mol, water
GAS_CONSTANT = 8.314462618  # J/(mol K)
TEMPERATURE = 300.0  # K
TIP3P_TO_WATER = 0.072 / 0.04729279  # scale of the TIP3P surface tensions to real water
CLASS_DIAMETERS_NM = (4.0, 6.0, 8.0, 10.0)  # surface-tension classes (core diameter)
CLASS_LIMITS_NM = (5.0, 7.0, 9.0)  # d_c below 5 nm -> class 4 nm, below 7 -> 6, below 9 -> 8
BETA_SAMPLES = 160  # bracketing grid of the filling angle
BISECTIONS = 40
GOLDEN_STEPS = 30  # refinement of the residual's maximum (merged roots, the rupture)
ERROR_SAMPLES = 257  # gap fractions at which the table's interpolation error is measured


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
    = -ln(RH)/lambda_K in 1/nm. The larger root is bracketed on BETA_SAMPLES angles and bisected;
    where the two roots are too close to bracket (just before the rupture) the refined maximum
    of the residual decides, and the meniscus sits at that maximum."""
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
    out = np.where(has_root, 0.5 * (lo + hi), np.nan)
    merged = ~has_root & np.isfinite(g).any(axis=0)
    if merged.any():
        top, g_top = _residual_maximum(g[:, merged], beta, flat_gap[merged], flat_r[merged], curvature)
        out[np.flatnonzero(merged)[g_top >= 0.0]] = top[g_top >= 0.0]
    return out.reshape(gap.shape)


def _residual_maximum(g, beta, gap, radius, curvature):
    """(beta, residual) at the maximum over beta of the Kelvin residual, from the samples g
    (angles, points) refined by golden-section search within the samples next to the best one."""
    k = np.clip(np.nanargmax(np.where(np.isfinite(g), g, -np.inf), axis=0), 1, len(beta) - 2)
    a, b = beta[k - 1], beta[k + 1]
    f = lambda x: np.nan_to_num(_kelvin_residual(x, gap, radius, curvature), nan=-np.inf)  # noqa: E731
    ratio = 0.5 * (np.sqrt(5.0) - 1.0)
    for _ in range(GOLDEN_STEPS):
        c, d = b - ratio * (b - a), a + ratio * (b - a)
        left = f(c) > f(d)
        a, b = np.where(left, a, c), np.where(left, d, b)
    top = 0.5 * (a + b)
    g_top, g_sample = f(top), np.nan_to_num(g[k, np.arange(g.shape[1])], nan=-np.inf)
    better = g_sample > g_top  # the search can fall off a sample next to an impossible geometry
    return np.where(better, beta[k], top), np.maximum(g_top, g_sample)


def _bridged(gap, radius, curvature) -> np.ndarray:
    """Whether a meniscus exists at gap D, radius R and curvature (nm, 1/nm; broadcast): the
    largest 1/r_m - 1/l_m over the filling angle reaches the curvature."""
    gap, radius, curvature = (a.reshape(-1) for a in np.broadcast_arrays(*(np.asarray(v, float) for v in
                                                                           (gap, radius, curvature))))
    beta = np.linspace(1e-6, 0.5 * np.pi - 1e-6, BETA_SAMPLES)
    g = _kelvin_residual(beta[:, None], gap[None, :], radius[None, :], curvature[None, :])
    bridged = np.zeros(g.shape[1], bool)
    ok = np.isfinite(g).any(axis=0)
    bridged[ok] = _residual_maximum(g[:, ok], beta, gap[ok], radius[ok], curvature[ok])[1] >= 0
    return bridged


def rupture_gap(radius, gamma, rh: float, offset: float, s_lo: float) -> np.ndarray:
    """Largest nominal gap s (nm) with a meniscus, per meniscus radius R (nm) and surface tension
    gamma (N/m; broadcast), D = s + offset, by bisection on `_bridged` between s_lo (bridged) and
    20 nm, less 1e-9 nm so that a gap computed to it is bridged whatever its rounding."""
    radius, curvature = np.broadcast_arrays(np.asarray(radius, float),
                                            -np.log(rh) / kelvin_length(np.asarray(gamma, float)))
    lo, hi = np.full(radius.shape, float(s_lo)), np.full(radius.shape, 20.0)
    for _ in range(40):  # 20 nm / 2^40: 2e-11 nm
        mid = 0.5 * (lo + hi)
        bridged = _bridged(mid + offset, radius, curvature).reshape(radius.shape)
        lo, hi = np.where(bridged, mid, lo), np.where(bridged, hi, mid)
    return lo - 1e-9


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
    """Axes of the capillary table (kernel units): meniscus radius nodes R_k = r_lo exp(k dlogr)
    (nr of them); at each, ns gap nodes spaced evenly from s_lo to that radius's rupture gap;
    `range` is the largest gap with a meniscus."""

    s_lo: float
    ns: int
    r_lo: float
    dlogr: float
    nr: int
    range: float


class CapillaryTable:
    """F_cap over (class, R, gap fraction) in kernel force units, as a Taichi field `values`:
    values[c, k, m] the force of class c at radius node k and gap s_lo + u_m (s_rup - s_lo),
    u_m = m / (ns - 1); values[c, k, ns] the rupture gap s_rup of that node (nm). Interpolated
    rupture-aligned (`capillary`): menisci of neighbouring radii are blended at the same fraction
    of their own rupture gaps, so the rupture itself is interpolated, not smeared."""

    def __init__(self, radii_nm: np.ndarray, rh: float, water_shell_nm: float, gap_step_nm: float,
                 radius_nodes: int, walls: bool = True):
        radii_nm = np.asarray(radii_nm, float)
        self.rh = float(rh)
        self.water = water_layer(rh)
        self.water_shell = float(water_shell_nm)
        r_w = radii_nm - self.water_shell + self.water
        r_lo, r_hi = float(r_w.min()), float(2.0 * r_w.max() if walls else r_w.max())
        r_hi = max(r_hi, r_lo * (1 + 1e-9) + 1e-9)
        radius = np.geomspace(r_lo, r_hi, radius_nodes)
        self.gammas = np.array([surface_tension(c, rh) for c in range(len(CLASS_DIAMETERS_NM))])
        s_lo = -2.0 * self.water_shell  # cores touching; closer gaps read the first node
        self.offset = 2.0 * self.water_shell - 2.0 * self.water  # D = s + offset
        inputs = {"radius": radius.tolist(), "rh": self.rh, "water_shell": self.water_shell, "gap_step": gap_step_nm}
        nodes = cached_arrays("capillary", inputs, __file__, lambda: self._tabulate(radius, s_lo, gap_step_nm))
        rupture, values = nodes["rupture"], nodes["values"]
        ns = values.shape[2]
        dlogr = float(np.log(r_hi / r_lo) / (radius_nodes - 1))
        self.grid = CapillaryGrid(s_lo, ns, r_lo, dlogr, radius_nodes, float(rupture.max()))
        self._nodes = (values, rupture, radius)
        self._error: tuple[float, float] | None = None
        self.values_np = to_kernel(values * 1e-9, Dim.FORCE)
        padded = np.zeros((*values.shape[:2], fieldpool.rounded(ns + 1)))  # a pooled shape (fieldpool)
        padded[:, :, :ns] = self.values_np
        padded[:, :, ns] = rupture
        self.values = fieldpool.field(self, "capillary.values", ti.f64, padded.shape)
        self.values.from_numpy(padded)

    def _tabulate(self, radius: np.ndarray, s_lo: float, gap_step_nm: float) -> dict[str, np.ndarray]:
        """The rupture gaps (classes, nr) of the radius nodes and the forces at their gap nodes
        (`_forces`), at most gap_step_nm apart: the costly part, kept by `array_cache`."""
        rupture = rupture_gap(radius[None, :], self.gammas[:, None], self.rh, self.offset, s_lo)
        ns = int(np.ceil((rupture.max() - s_lo) / gap_step_nm)) + 1
        return {"rupture": rupture, "values": self._forces(rupture, radius, s_lo, ns)}

    def _forces(self, rupture: np.ndarray, radius: np.ndarray, s_lo: float, ns: int) -> np.ndarray:
        """F_cap (nN) at the gap nodes of every class and radius node: (classes, nr, ns)."""
        u = np.linspace(0.0, 1.0, ns)
        return np.stack([capillary_force(s_lo + u[None, :] * (rupture[c][:, None] - s_lo) + self.offset,
                                         radius[:, None], g, self.rh) for c, g in enumerate(self.gammas)])

    def error(self) -> tuple[float, float]:
        """(force error, rupture error in nm) of the table, measured once on first request
        (`_interpolation_error`)."""
        if self._error is None:
            self._error = self._interpolation_error(*self._nodes, self.grid.s_lo, self.grid.ns)
        return self._error

    def describe(self) -> dict:
        """The table's resolution and measured error, for results.json."""
        force, rupture = self.error()
        return {"radius_nodes": self.grid.nr, "gap_nodes": self.grid.ns, "force_error": force,
                "rupture_error_m": rupture * 1e-9}

    def _interpolation_error(self, values, rupture, radius, s_lo: float, ns: int) -> tuple[float, float]:
        """(force error, rupture error in nm) of the table between its radius nodes, at the
        geometric-mean radius of each radius cell (where `capillary` blends the two nodes half and
        half): the largest |table - equations| at ERROR_SAMPLES fractions of the way to the
        rupture (each at its own rupture gap), as a fraction of the peak force there, and the
        largest distance between the interpolated and the true rupture gap."""
        mid = np.sqrt(radius[1:] * radius[:-1])
        u = np.linspace(0.0, 1.0, ERROR_SAMPLES)[None, :]
        force, gap = 0.0, 0.0
        truth = rupture_gap(mid[None, :], self.gammas[:, None], self.rh, self.offset, s_lo)
        for c, g in enumerate(self.gammas):
            true = truth[c]
            gap = max(gap, float(np.abs(0.5 * (rupture[c][1:] + rupture[c][:-1]) - true).max()))
            table = 0.5 * (_along(values[c][1:], u, ns) + _along(values[c][:-1], u, ns))
            exact = capillary_force(s_lo + u * (true[:, None] - s_lo) + self.offset, mid[:, None], g, self.rh)
            peak = np.maximum(np.abs(exact).max(axis=1, keepdims=True), 1e-300)
            force = max(force, float((np.abs(table - exact) / peak).max()))
        return force, gap


def _along(rows: np.ndarray, u: np.ndarray, ns: int) -> np.ndarray:
    """Linear interpolation of table rows (k, ns) at gap fractions u (1, m) in [0, 1]."""
    f = np.minimum(u * (ns - 1), ns - 1.000001)
    i = np.floor(f).astype(int)
    w = f - i
    return rows[:, i[0]] * (1 - w) + rows[:, i[0] + 1] * w


class Config(Section):
    """The meniscus: relative humidity (0, dry, only with the capillary term off) and the force
    table's gap spacing (at most) and number of log-spaced radius nodes (docs/capillary_table.md)."""

    capillary: StrictBool = True
    relative_humidity: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.5
    table_gap_step: Annotated[Length, Field(gt=0, le=0.1e-9)] = 0.002e-9
    table_radius_nodes: Annotated[int, Field(ge=2, le=4096)] = 32

    @model_validator(mode="after")
    def _humid_for_capillary(self) -> "Config":
        if self.capillary and self.relative_humidity == 0.0:
            raise ValueError("relative_humidity = 0 (dry) leaves no meniscus: set contact.capillary = false, or a "
                             "humidity 0 < relative_humidity < 1")
        return self


@ti.func
def normal(c, P: ti.template(), M: ti.template()):
    """F_cap of a contact (ContactT) from the run's table M.table, M.grid."""
    return interpolate(M.table, M.grid[None], c.s, c.r_w, c.cls)


@ti.func
def interpolate(values: ti.template(), grid: ti.template(), s, r_w, cls: ti.i32):
    """F_cap (kernel force units, < 0 attraction) at nominal gap s (nm) and meniscus radius r_w
    (nm) for surface-tension class cls, rupture-aligned (`CapillaryTable`): the rupture gap of r_w
    is interpolated between its radius nodes (log-spaced), then both nodes are read at the same
    fraction of the way to it and blended; gaps below the table read its first node, gaps beyond
    the rupture give 0. `grid` is a struct with the CapillaryGrid axes."""
    # the node index clamped as an integer: a float bound such as nr - 1.000001 rounds to nr - 1
    # in f32 and read one radius node beyond the table (NaN forces, or a crash, for the largest
    # particle on a wall)
    fr = ti.min(ti.max(ti.log(r_w / grid.r_lo) / grid.dlogr, 0.0), grid.nr - 1.0)
    i_r = ti.min(ti.cast(ti.floor(fr), ti.i32), grid.nr - 2)
    wr = fr - i_r
    rupture = (1 - wr) * values[cls, i_r, grid.ns] + wr * values[cls, i_r + 1, grid.ns]
    f = 0.0
    if s <= rupture:
        fu = ti.min(ti.max((s - grid.s_lo) / (rupture - grid.s_lo), 0.0) * (grid.ns - 1), grid.ns - 1.0)
        i_u = ti.min(ti.cast(ti.floor(fu), ti.i32), grid.ns - 2)
        wu = fu - i_u
        f = (1 - wr) * ((1 - wu) * values[cls, i_r, i_u] + wu * values[cls, i_r, i_u + 1]) + \
            wr * ((1 - wu) * values[cls, i_r + 1, i_u] + wu * values[cls, i_r + 1, i_u + 1])
    return f
