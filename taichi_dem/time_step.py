"""The automatic time step (docs/time_step.md): the period of the stiffest oscillator of the
contacts of every component pair present and of the sinter bridges, and dt = safety x that period,
checked against a given dt. Kernel units (nm, ps, ag).
"""
import logging
import math
import typing
from dataclasses import dataclass

import numpy as np

from taichi_dem.config import DemSection
from taichi_dem.forces import normal_force_samples
from taichi_dem.measure import bond_vectors
from taichi_dem.model import CAPILLARY, N_COMPONENTS, ROLLING, TANGENTIAL, ContactModel
from taichi_dem.physics import hertz_wall, rolling, tangential
from taichi_dem.physics.sinter_bridge import BridgeModel
from taichi_dem.snapshot import Snapshot
from taichi_dem.units import Dim, to_kernel, to_si

log = logging.getLogger(__name__)


class UnstableTimeStepError(ValueError):
    """The requested time step is above the stable limit."""


@dataclass(frozen=True)
class TimeStep:
    """dt (ps) and where it comes from: the period (ps) of the stiffest contact oscillator (the
    stiffness k, ag/ps^2, on the reduced mass, ag, of the pair or wall contact whose
    omega^2 = k / mass is largest) and of the stiffest sinter-bridge mode (inf without bridges);
    safety = dt / the shorter period, so dt omega = 2 pi safety."""

    dt: float
    contact_period: float
    k_max: float
    mass: float
    bridge_period: float = math.inf

    @property
    def period(self) -> float:
        return min(self.contact_period, self.bridge_period)

    @property
    def stiffest(self) -> str:
        return "sinter bridge" if self.bridge_period < self.contact_period else "contact"

    @property
    def safety(self) -> float:
        return self.dt / self.period

    def describe(self) -> dict:
        return {"dt_s": to_si(self.dt, Dim.TIME), "period_s": to_si(self.period, Dim.TIME),
                "safety": self.safety, "stiffest": self.stiffest,
                "contact_period_s": to_si(self.contact_period, Dim.TIME),
                "bridge_period_s": to_si(self.bridge_period, Dim.TIME) if math.isfinite(self.bridge_period) else None,
                "contact_stiffness_N_per_m": to_si(self.k_max, Dim.STIFFNESS),
                "contact_reduced_mass_kg": to_si(self.mass, Dim.MASS)}


def time_step_for(model: ContactModel, radii_nm: np.ndarray, cfg: DemSection, bridges: BridgeModel | None = None,
                  bond_geometry: tuple[np.ndarray, ...] | None = None,
                  components: np.ndarray | None = None, hertz_walls: typing.Sequence[tuple[float, float]] = ()
                  ) -> TimeStep:
    """Time step from the stiffest oscillator: contacts (pairs of the smallest to the largest
    radii present and wall contacts, of every component pair present, each on its reduced mass,
    with the normal stiffness sampled from the reach down to the largest overlap a contact may
    reach, dem.max_overlap or touching cores, and the tangential spring with the rotation it
    drives; `_contact_oscillators`) and, with `bridges`, every bridge of `bond_geometry` =
    (r_sb, L0, R_i, R_j) (nm arrays; `BridgeModel.angular_frequencies_sq`; with model.on_bonded
    the stiffest contact's omega^2 added, its springs in parallel with the bridge's); checked against
    dem.time_step when given. `components` (per particle; default every component) matter only
    when the components' parameters differ. `hertz_walls`: (E*, G*) of the Hertz walls present
    (kernel units; `hertz_wall.stiffest` at the same deepest overlap, on the particle's mass).
    docs/time_step.md has the energy error per safety."""
    radii_nm = np.asarray(radii_nm, float)
    if model.uniform:
        present, components = [0], np.zeros(len(radii_nm), int)
    elif components is None:
        present, components = list(range(N_COMPONENTS)), None
    else:
        components = np.asarray(components, int)
        present = sorted(set(components.tolist()))
    deepest = model.core_contact_overlap if cfg.max_overlap is None else to_kernel(cfg.max_overlap, Dim.LENGTH)
    best = (0.0, 0.0, 1.0)
    for c in present:
        for d in present:
            if d < c:
                continue
            best = _stiffer(best, *_contact_oscillators(model, _sample_radii(radii_nm, components, c),
                                                        _sample_radii(radii_nm, components, d), c, d, deepest))
        for e_star, g_star in hertz_walls:
            r = _sample_radii(radii_nm, components, c)
            k = hertz_wall.stiffest(e_star, g_star, r + model.contact_shell, deepest)
            best = _stiffer(best, k / model.mass(r, c), k, model.mass(r, c))
    contact_period = 2.0 * math.pi / math.sqrt(best[0])
    bridge_period = math.inf
    if bridges is not None and bond_geometry is not None and len(bond_geometry[0]):
        r_sb, length0, r_i, r_j = (np.asarray(v, float) for v in bond_geometry)
        a_i, a_j = bridges.levers(length0, r_i, r_j, model.contact_shell)
        light = int(np.argmin(model.density))  # bridges may join components: the lighter one, conservatively
        w2 = bridges.angular_frequencies_sq(r_sb, length0, a_i, a_j, model.mass(r_i, light),
                                            model.mass(r_j, light), model.inertia(r_i, light),
                                            model.inertia(r_j, light))
        # contact.on_bonded: the contact springs act beside the bridge's, in parallel (an upper bound)
        bridge_period = 2.0 * math.pi / math.sqrt(float(w2.max()) + (best[0] if model.on_bonded else 0.0))
    period = min(contact_period, bridge_period)
    given = None if cfg.time_step == "auto" else cfg.time_step / 1e-12
    dt = choose_time_step(period, given, cfg.time_step_safety, cfg.max_safety, cfg.allow_unstable_time_step)
    return TimeStep(dt, contact_period, best[1], best[2], bridge_period)


def _stiffer(best: tuple[float, float, float], w2: np.ndarray, k: np.ndarray,
             mass: np.ndarray) -> tuple[float, float, float]:
    """(omega^2, k, mass) of the stiffest of `best` and the oscillators (w2, k, mass)."""
    worst = int(np.argmax(w2))
    return (float(w2[worst]), float(k[worst]), float(mass[worst])) if w2[worst] > best[0] else best


def _sample_radii(radii_nm: np.ndarray, components: np.ndarray | None, c: int) -> np.ndarray:
    """The smallest, quartile and largest radii (nm) of component c (all radii when not known)."""
    mine = radii_nm if components is None or not (components == c).any() else radii_nm[components == c]
    return np.unique(np.quantile(mine, [0.0, 0.25, 0.5, 0.75, 1.0]))


def _contact_oscillators(model: ContactModel, r_a: np.ndarray, r_b: np.ndarray, c: int, d: int,
                         deepest: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(omega^2, stiffness, reduced mass) of the contacts of radii r_a (component c) with r_b
    (component d) and, when c == d, with a wall: the normal stiffness sampled over the gaps the
    contact may reach (the capillary rupture excluded, a jump, not a spring), the tangential
    spring's (it turns both bodies) and the rolling spring's on the moments of inertia."""
    a, b = (v.ravel() for v in np.meshgrid(r_a, np.append(r_b, -1.0) if c == d else r_b, indexing="ij"))
    gaps = np.linspace(model.delta_h - deepest, model.reach, 1200)
    forces = normal_forces(model, a, b, gaps, model.terms, c, d)
    bridge = forces - normal_forces(model, a, b, gaps, model.terms & ~CAPILLARY, c, d)
    gone = np.abs(bridge) <= 1e-9 * max(float(np.abs(bridge).max()), 1e-300)
    rupture = ~gone[:, :-1] & gone[:, 1:]
    repulsion = normal_forces(model, a, b, np.array([-model.delta_h, 0.0]), 0, c, d)
    if not (repulsion[:, 0] > 0).all():
        raise ValueError("contact model: the adhesion at the nominal centre distance is not attractive, so the "
                         "calibrated repulsion stiffness k_n is not positive; check contact.relative_humidity and "
                         "contact.solvation_force")
    m_a, m_b = model.mass(a, c), model.mass(np.abs(b), d)
    m_red = np.where(b > 0, m_a * m_b / (m_a + m_b), m_a)
    k = stiffness_from_samples(gaps, forces, ~rupture)
    pair = model.pair(c, d)
    area = _contact_areas(model, a, b, deepest)
    if model.terms & TANGENTIAL:  # the spring turns both bodies too: 1/m_i + 1/m_j + a_i^2/I_i + a_j^2/I_j
        k = np.maximum(k, tangential.SPHERE_ROTATION * tangential.spring(pair, area))
    w2 = k / m_red
    if model.terms & ROLLING:  # the rolling spring k_t R*^2 on 1/I_i + 1/I_j, as an equivalent k on m_red
        d_a, d_b = a + model.contact_shell, np.abs(b) + model.contact_shell
        r_star = np.where(b > 0, d_a * d_b / (d_a + d_b), d_a)
        inv_inertia = 1.0 / model.inertia(a, c) + np.where(b > 0, 1.0 / model.inertia(np.abs(b), d), 0.0)
        w2_roll = rolling.spring(pair, area, r_star) * inv_inertia
        k = np.maximum(k, w2_roll * m_red)
        w2 = np.maximum(w2, w2_roll)
    return w2, k, m_red


def _contact_areas(model: ContactModel, r_i: np.ndarray, r_j: np.ndarray, delta: float) -> np.ndarray:
    """Contact circle areas (nm^2) of the DEM spheres of nominal radii r_i, r_j (r_j <= 0: a wall)
    at DEM overlap delta (nm): the numpy twin of `geometry.contact_area` for the time step."""
    d_i, d_j = r_i + model.contact_shell, np.abs(r_j) + model.contact_shell
    r = d_i + d_j - delta
    x = (d_i**2 - d_j**2 + r**2) / (2.0 * r)
    pair = np.pi * np.maximum(d_i**2 - x**2, 0.0)
    return np.where(r_j > 0, pair, np.pi * np.maximum(d_i**2 - (d_i - delta) ** 2, 0.0))


def bond_geometry(snap: Snapshot) -> tuple[np.ndarray, ...]:
    """(r_sb, L0, R_i, R_j) in nm of the intact bridges of a snapshot (L0 the stored rest length,
    or the minimum-image centre distance)."""
    keep = snap.bond_intact
    i, j = snap.bonds[keep, 0], snap.bonds[keep, 1]
    length0 = bond_vectors(snap)[1][keep]
    return snap.bond_r[keep] * 1e9, length0 * 1e9, snap.radius[i] * 1e9, snap.radius[j] * 1e9


def normal_forces(model: ContactModel, r_i: np.ndarray, r_j: np.ndarray, gaps: np.ndarray, terms: int,
                   c_i: int = 0, c_j: int = 0) -> np.ndarray:
    """Normal force (kernel units) of resting pairs r_i, r_j (nm; r_j <= 0 a wall) of components
    c_i, c_j at nominal gaps: rows pairs, columns gaps."""
    ri = np.repeat(r_i, len(gaps)).astype(np.float64)
    rj = np.repeat(r_j, len(gaps)).astype(np.float64)
    s = np.tile(gaps, len(r_i)).astype(np.float64)
    ci, cj = np.full(len(s), c_i, np.int32), np.full(len(s), c_j, np.int32)
    out = np.zeros_like(s)
    owner = np.empty(0)  # dies at return, so the pooled fields serve the next call (one compiled kernel)
    normal_force_samples(ri, rj, ci, cj, s, out, model.fields(owner), terms)
    return out.reshape(len(r_i), len(gaps))


def choose_time_step(period: float, time_step: float | None, safety: float, max_safety: float,
                     allow_unstable: bool) -> float:
    """dt = safety x period when time_step is None; a given time_step (ps) above max_safety x
    period is refused unless allow_unstable."""
    if time_step is None:
        return safety * period
    if time_step > max_safety * period and allow_unstable:
        log.warning("dem.time_step = %.4g s is %.3g x the stable limit %.4g s (dem.max_safety x the period of the "
                    "stiffest oscillator); running anyway, as dem.allow_unstable_time_step = true", time_step * 1e-12,
                    time_step / (max_safety * period), max_safety * period * 1e-12)
    elif time_step > max_safety * period:
        raise UnstableTimeStepError(
            f"dem.time_step = {time_step * 1e-12:.4g} s is above the stable limit {max_safety:g} x the "
            f"period of the stiffest oscillator {period * 1e-12:.4g} s = {max_safety * period * 1e-12:.4g} s; "
            f"use dem.time_step = \"auto\" (safety {safety:g}) or at most {max_safety * period:.4g} ps, "
            "or set dem.allow_unstable_time_step = true")
    return float(time_step)


def stiffness_from_samples(gaps: np.ndarray, forces: np.ndarray, use: np.ndarray) -> np.ndarray:
    """Largest |dF/ds| per row of force samples (rows: pairs, columns: gaps), by finite
    differences over the intervals where `use` (rows, columns - 1) is true."""
    slope = np.abs(np.diff(forces, axis=1)) / np.diff(gaps)[None, :]
    return np.where(use, slope, 0.0).max(axis=1)
