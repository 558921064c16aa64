"""Verification scenes: small DEM experiments with a known answer, for the tests and the
benchmarks. Kernel units (nm, ps, ag).

`released_pair_energy_error`: two free spheres released at rest at nominal gap s0 inside the
adhesive well, undamped, central (no tangential terms). Their energy E = kinetic + U(s), with
U(s) = integral from s to beyond the reach of F(s') ds' (F > 0 repels) evaluated by the trapezoid
rule on the kernel's own normal-force samples, is conserved by the exact dynamics; velocity Verlet
conserves it up to an error bounded in time and of order (omega dt)^2 (docs/time_step.md).

`released_cluster_energy`: the same for a free cluster of many particles of the size table's
extremes, released at rest with every contact off its equilibrium gap: E = kinetic + the sum of
U(s) over every pair, sampled over a fixed simulated time, for the error and the drift per step
of each precision and time step (`benchmarks/energy_drift.py`).
"""
import numpy as np

from taichi_dem.backend import active_backend
from taichi_dem.dem import Simulation, dem_state
from taichi_dem.time_step import normal_forces, time_step_for
from taichi_dem.config import ContactSection, DemSection
from taichi_dem.model import ContactModel
from taichi_dem.snapshot import Snapshot

SCENE_CAPACITY = 64


def pair_potential(model: ContactModel, r_i: float, r_j: float, samples: int = 40_001):
    """(gaps, U): the normal-force potential (energy units) of a resting pair of nominal radii
    r_i, r_j (nm) from the deepest overlap (cores touching) to 0.01 nm beyond the reach; the
    force is 0 from the reach on, where the pair kernel cuts every law."""
    gaps = np.linspace(model.delta_h - model.core_contact_overlap, model.reach + 0.01, samples)
    f = np.where(gaps < model.reach, normal_forces(model, np.array([r_i]), np.array([r_j]), gaps, model.terms)[0], 0.0)
    work = 0.5 * (f[1:] + f[:-1]) * np.diff(gaps)
    return gaps, np.append(np.cumsum(work[::-1])[::-1], 0.0)


def released_pair_energy_error(radius: float, s0: float, safety: float, periods: float = 20.0,
                               **contact) -> dict:
    """Largest |E(t) - E(0)| of the released pair of equal nominal radii `radius` (nm) released
    at gap s0 (nm), over `periods` contact periods at dt = safety x the automatic time step's
    period, as a fraction of the well depth -min U. `contact`: [contact] keys (damping and the
    tangential terms are switched off). Returns error, depth, dt, the period and dt omega."""
    contact = {**contact, "damping": False, "tangential": False, "rolling": False}
    radii = np.array([radius, radius])
    model = ContactModel.from_config(ContactSection(**contact), radii)
    pos = np.array([[50.0, 50.0, 50.0], [50.0 + 2 * radius + s0, 50.0, 50.0]])
    snap = Snapshot(pos=pos * 1e-9, radius=radii * 1e-9, box=np.array([100.0, 100.0, 100.0]) * 1e-9)
    step = time_step_for(model, radii, DemSection())
    dt = safety * step.period
    sim = Simulation(dem_state(snap, model, SCENE_CAPACITY), model, dt, substrate=False)
    gaps, potential = pair_potential(model, radius, radius)
    mass = float(sim.state.mass.to_numpy()[0])
    energy0 = float(np.interp(s0, gaps, potential))
    worst, steps = 0.0, int(np.ceil(periods / safety))
    for _ in range(steps):
        sim.run(1, check=False)
        p = sim.state.positions()
        v = sim.state.vel.to_numpy()[:2].astype(np.float64)
        gap = float(np.linalg.norm(p[1] - p[0])) - 2 * radius
        worst = max(worst, abs(0.5 * mass * float((v * v).sum()) + float(np.interp(gap, gaps, potential)) - energy0))
    sim.check()
    depth = -float(potential.min())
    return {"error": worst / depth, "depth": depth, "dt": dt, "period": step.period,
            "dt_omega": 2 * np.pi * safety, "precision": active_backend().precision}


CLUSTER_RADII = (1.5, 4.5, 11.5)  # nm: the smallest, a typical and the largest radius of the size table


def free_cluster(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(positions, radii) in nm of n particles of CLUSTER_RADII grown one at a time against a
    random earlier one at a nominal gap drawn in [-0.1, 0.3] nm (off the equilibrium gap 0),
    no two closer than touching-minus-0.1 nm, around the middle of a 200 nm box. A verification
    scene of at most SCENE_CAPACITY particles: each one is placed against those before it, so
    the growth is sequential by construction (it is the oracle's scene; a grower with other
    draws would change the reference energies), and it never scales with a film's N."""
    if not 0 < n <= SCENE_CAPACITY:
        raise ValueError(f"free_cluster: n = {n}; a verification cluster has 1 to {SCENE_CAPACITY} particles")
    rng = np.random.default_rng(seed)
    radii = rng.choice(CLUSTER_RADII, n)
    pos = np.zeros((n, 3))
    for k in range(1, n):
        while True:
            j = int(rng.integers(k))
            u = rng.normal(size=3)
            trial = pos[j] + u / np.linalg.norm(u) * (radii[j] + radii[k] + rng.uniform(-0.1, 0.3))
            gaps = np.linalg.norm(pos[:k] - trial, axis=1) - radii[:k] - radii[k]
            if (gaps[np.arange(k) != j] > 0.0).all():
                pos[k] = trial
                break
    return pos + 100.0, radii


def released_cluster_energy(safety: float, time_ps: float, n: int = 20, samples: int = 400, seed: int = 0,
                            **contact) -> dict:
    """E(t) of `free_cluster(n, seed)` released at rest, undamped and central (damping and the
    tangential terms off), at dt = safety x the automatic period, sampled `samples` times over
    `time_ps`: {"time": ps, "energy": E - E(0), "binding": the sum of the initially bound pairs'
    well depths, "dt", "period", "steps"} (energies ag nm^2/ps^2). Kinetic energy in f64 from the
    kernel's velocities; U of each pair from `pair_potential` of its two radii."""
    contact = {**contact, "damping": False, "tangential": False, "rolling": False}
    pos, radii = free_cluster(n, seed)
    model = ContactModel.from_config(ContactSection(**contact), radii)
    snap = Snapshot(pos=pos * 1e-9, radius=radii * 1e-9, box=np.array([200.0, 200.0, 200.0]) * 1e-9)
    step = time_step_for(model, radii, DemSection())
    sim = Simulation(dem_state(snap, model, SCENE_CAPACITY), model, safety * step.period, substrate=False)
    tables = {(a, b): pair_potential(model, a, b, 8001) for a in CLUSTER_RADII for b in CLUSTER_RADII if a <= b}
    i, j = np.triu_indices(n, 1)
    lo, hi = np.minimum(radii[i], radii[j]), np.maximum(radii[i], radii[j])
    kinds = [(key, (lo == key[0]) & (hi == key[1])) for key in tables]  # the pairs of each radius pair
    mass = sim.state.mass.to_numpy()[:n].astype(np.float64)

    def potential(gap: np.ndarray) -> float:
        return sum(float(np.interp(gap[m], *tables[key]).sum()) for key, m in kinds)

    def energy() -> float:
        p = sim.state.positions()[:n]
        v = sim.state.vel.to_numpy()[:n].astype(np.float64)
        return 0.5 * float((mass[:, None] * v * v).sum()) + potential(np.linalg.norm(p[i] - p[j], axis=1) - lo - hi)

    e0 = energy()
    bound = np.linalg.norm(pos[i] - pos[j], axis=1) - lo - hi < model.reach
    binding = sum(-float(tables[key][1].min()) * int((m & bound).sum()) for key, m in kinds)
    every = max(1, int(round(time_ps / sim.dt / samples)))
    times, energies = [0.0], [0.0]
    while sim.time < time_ps:
        sim.run(every, check=False)
        times.append(sim.time)
        energies.append(energy() - e0)
    sim.check()
    return {"time": np.array(times), "energy": np.array(energies), "binding": binding, "dt": sim.dt,
            "period": step.period, "steps": sim.steps, "precision": active_backend().precision}
