"""Reference curves (tests/data/physics; `python -m pytest tests/physics --regen` rewrites them):
each contact law's normal force against the gap for the size table's smallest and largest
particles, together and on a wall, at low, middle and high humidity; the screened Coulomb law
between unlike components; the sinter bridge's force and moments along a stretch, a slide, a bend
and a twist to its break; a Hertz collision; a released humid cluster under the full model.
Compared in every precision to a tolerance measured in it. The laws' own oracles are elsewhere
in tests/physics: the meniscus equations and the published checkpoints (test_adhesion), the
closed forms of van der Waals and Coulomb (test_pair_params), beam theory and the strengths
(test_sinter_bridge), the Hertz time (test_dem); here each curve also keeps its law's shape.
Kernel units: nm, ps, ag; forces ag nm/ps^2 = 1e-6 N, moments 1e-15 N m."""
import numpy as np
import pytest

from dem_helpers import ELASTIC, make_sim, normal_forces, positions
from taichi_dem.config import ContactSection
from taichi_dem.model import CAPILLARY, ELECTROSTATIC, SOLVATION, VDW, ContactModel
from taichi_dem.state import FLAG_DRIVEN
from taichi_dem.verify import free_cluster
from tolerance import per_precision

PAIRS = ((1.5, 1.5), (1.5, 11.5), (11.5, 11.5), (1.5, -1.0), (11.5, -1.0))  # nm; -1: a wall
LAWS = (("capillary", CAPILLARY), ("solvation", SOLVATION), ("vdw", VDW))
# Largest differences to the f64 curves (of each column's largest value), measured: the laws
# 5e-12 in mixed (they evaluate in f64 there; only stored forces are f32) and 2.3e-5 in f32
# (the screened Coulomb exponential); the runs 1.6e-8 (mixed) and 1.5e-5 (f32, the collision)
FORCE_RTOL = per_precision(f64=1e-9, mixed=1e-9, f32=1e-4)
RUN_RTOL = per_precision(f64=1e-9, mixed=1e-6, f32=1e-4)
BREAK_RTOL = per_precision(f64=1e-9, mixed=1e-6, f32=1e-3)  # f32: the bend breaks a step later (3e-4)


def _tag(r_i: float, r_j: float) -> str:
    return f"{r_i:g}_{'wall' if r_j <= 0 else f'{r_j:g}'}"


@pytest.mark.parametrize("rh", [0.05, 0.5, 0.95])
def test_pair_laws_against_the_gap(backend, reference, rh):
    """Repulsion, capillary, solvation and van der Waals forces from touching cores to beyond the
    reach; the repulsion is k sqrt(R*) (delta_h - s)^1.5 (one constant per pair)."""
    model = ContactModel.from_config(ContactSection(relative_humidity=rh, van_der_waals=True),
                                     np.array([1.5, 2.5, 11.5]))
    gaps = np.linspace(model.delta_h - model.core_contact_overlap, model.reach + 0.05, 241)
    columns = {"gap_nm": gaps}
    for r_i, r_j in PAIRS:
        rest = normal_forces(model, r_i, r_j, gaps, 0)[0]
        pressed = gaps < model.delta_h - 0.01
        shape = rest[pressed] / (model.delta_h - gaps[pressed]) ** 1.5
        assert np.ptp(shape) < 1e-6 * shape.max() and (rest[~pressed] >= 0).all()
        columns[f"repulsion_{_tag(r_i, r_j)}"] = rest
        for name, bit in LAWS:
            columns[f"{name}_{_tag(r_i, r_j)}"] = normal_forces(model, r_i, r_j, gaps, bit)[0] - rest
    reference.compare(f"pair_laws_rh{rh:g}", columns, FORCE_RTOL,
                      f"normal force (1e-6 N) of resting pairs (nominal radii nm, wall) at nominal gap s (nm), "
                      f"RH {rh:g}, default [contact] with van_der_waals on, film radii 1.5-11.5 nm")


def test_screened_coulomb_between_components(backend, reference):
    """The double-layer force of like (A-A, B-B) and unlike (A-B) potentials against the gap."""
    cfg = ContactSection(**ELASTIC, electrostatic=True, A={"surface_potential": "-30 mV"},
                         B={"surface_potential": "+20 mV"})
    model = ContactModel.from_config(cfg, np.array([1.5, 11.5]))
    gaps = np.linspace(0.0, model.reach + 0.05, 121)
    columns = {"gap_nm": gaps}
    for c, d in ((0, 0), (0, 1), (1, 1)):
        for r_i, r_j in ((1.5, 11.5), (11.5, -1.0)):
            f = normal_forces(model, r_i, r_j, gaps, ELECTROSTATIC, c, d)[0] - normal_forces(model, r_i, r_j, gaps, 0,
                                                                                              c, d)[0]
            assert (f <= 0).all() if c != d else (f >= 0).all()  # unlike attract, like repel
            columns[f"coulomb_{'AB'[c]}{'AB'[d]}_{_tag(r_i, r_j)}"] = f
    reference.compare("screened_coulomb", columns, FORCE_RTOL,
                      "screened Coulomb force (1e-6 N), A -30 mV, B +20 mV, against the nominal gap (nm)")


BRIDGE_MOTIONS = {  # velocity (nm/ps) and spin (1/ps) of the driven particle j; particle i is held
    "stretch": ((4e-4, 0.0, 0.0), (0.0, 0.0, 0.0)),
    "slide": ((0.0, 8e-4, 0.0), (0.0, 0.0, 0.0)),
    "bend": ((0.0, 0.0, 0.0), (0.0, 0.0, 2e-4)),
    "twist": ((0.0, 0.0, 0.0), (8e-4, 0.0, 0.0)),
}


@pytest.mark.parametrize("motion", list(BRIDGE_MOTIONS))
def test_sinter_bridge_loaded_to_its_break(backend, reference, motion):
    """A 5/5 nm bonded pair, one particle held, the other driven: the bridge's axial and shear
    force and bending and twisting moment every 100 steps while it holds, compared on the table's
    largest value (forces in 1e-6 N and moments in 1e-15 N m are of one size at the nm lever
    arms), rising monotonically; then the step it broke at and its stresses then (the log)."""
    vel, omega = BRIDGE_MOTIONS[motion]
    sim, _ = make_sim([[50.0, 50.0, 50.0], [55.0, 50.0, 50.0]], [2.5, 2.5], bonds=[[0, 1]], vel=[[0, 0, 0], vel],
                      omega=[[0, 0, 0], omega], flags=[FLAG_DRIVEN, FLAG_DRIVEN], **ELASTIC)
    rows = []
    while sim.steps < 40_000 and sim.broken_bridges() == 0:
        data = {k: getattr(sim.bonds.data, k).to_numpy()[0].astype(float) for k in ("f_n", "f_s", "m_b", "m_t")}
        rows.append([sim.steps, *(np.linalg.norm(np.atleast_1d(data[k])) for k in data)])
        sim.run(100, check=False)
    rows = np.array(rows[1:])
    assert sim.broken_bridges() == 1 and (np.diff(rows[:, 1:].max(axis=1)) > 0).all()
    reference.compare(f"sinter_bridge_{motion}", dict(zip(("step", "f_n", "f_s", "m_b", "m_t"), rows.T)),
                      RUN_RTOL, f"|F_n|, |F_s| (1e-6 N), |M_b|, |M_t| (1e-15 N m) of a 5/5 nm sinter bridge, {motion} "
                      f"at j's velocity {vel} nm/ps and spin {omega} 1/ps, every 100 steps while it holds",
                      common_scale=True)
    log = sim.breaks()
    reference.compare(f"sinter_bridge_{motion}_break",
                      {"bond": log["bond"], "step": log["step"],
                       "stress_Pa": np.maximum(log["sigma_Pa"], log["tau_Pa"])}, BREAK_RTOL,
                      f"the break of sinter_bridge_{motion}: its step and the larger of the fibre and shear stress (Pa)")


def test_hertz_collision_trajectory(backend, reference):
    """Two dry elastic 5 nm particles meeting head on at 2 x 1 m/s: their centre distance and the
    first one's velocity every 10 steps; the rebound leaves the kinetic energy it came with."""
    sim, _ = make_sim([[50.0, 50.0, 50.0], [55.152, 50.0, 50.0]], [2.5, 2.5], vel=[[1e-3, 0, 0], [-1e-3, 0, 0]],
                      **ELASTIC)
    sim.dt = sim.dt / 20
    e0 = sim.kinetic_energy()
    rows = []
    for _ in range(150):
        sim.run(10, check=False)
        p = positions(sim)
        rows.append([sim.steps, np.linalg.norm(p[1] - p[0]), float(sim.state.vel.to_numpy()[0, 0])])
    rows = np.array(rows)
    assert rows[:, 1].min() < 5.15 < rows[-1, 1] and rows[-1, 2] < 0  # touched, came apart, bounced back
    assert sim.kinetic_energy() == pytest.approx(e0, rel=per_precision(f64=1e-6, mixed=1e-4, f32=1e-4))
    reference.compare("hertz_collision", dict(zip(("step", "distance_nm", "v_x_nm_per_ps"), rows.T)),
                      RUN_RTOL, "head-on collision of two dry elastic 2.5 nm particles at +-1e-3 nm/ps, dt = 1/20 of the "
                      "automatic step: centre distance (nm) and v_x of the first (nm/ps) every 10 steps")


def test_humid_cluster_under_the_full_model(backend, reference):
    """Eight particles of 1.5, 4.5 and 11.5 nm released off their equilibrium gaps at RH 0.5 with
    every default law (damping, friction and rolling included): each one's displacement every
    200 steps; the cluster stays bound (no particle leaves it) and comes towards rest."""
    pos, radii = free_cluster(8, seed=3)
    sim, _ = make_sim(pos - 50.0, radii, box_nm=(100.0, 100.0, 100.0))
    start = positions(sim)[:8]
    e0 = None
    rows = []
    for _ in range(15):
        sim.run(200, check=False)
        if e0 is None:
            e0 = sim.kinetic_energy()
        rows.append([sim.steps, *(positions(sim)[:8] - start).ravel()])
    rows = np.array(rows)
    assert np.abs(rows[:, 1:]).max() < 2.0 and sim.kinetic_energy() < e0  # bound, settling
    names = ["step"] + [f"{axis}{k}" for k in range(8) for axis in "xyz"]
    reference.compare("humid_cluster", dict(zip(names, rows.T)), RUN_RTOL,
                      "displacement (nm) of each particle of verify.free_cluster(8, seed=3) released at rest, "
                      "RH 0.5, default [contact], automatic dt, every 200 steps", common_scale=True)
