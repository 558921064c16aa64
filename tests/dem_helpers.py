"""Small DEM scenes for the physical-oracle tests (kernel units: nm, ps, ag)."""
import numpy as np

from taichi_dem.config import ContactSection, DemSection
from taichi_dem.snapshot import Snapshot

CAPACITY = 64  # one field shape for every small scene, so compiled kernels are reused
ELASTIC = dict(capillary=False, solvation=False, damping=False, tangential=False, rolling=False)


def make_sim(pos_nm, radii_nm, box_nm=(100.0, 100.0, 100.0), *, substrate=False, dt=None, vel=None, omega=None,
             flags=None, capacity=CAPACITY, background_damping=0.0, **contact):
    """A Simulation of spheres at pos_nm with nominal radii radii_nm; vel in nm/ps, omega in 1/ps."""
    from taichi_dem.dem import Simulation, dem_state, time_step_for
    from taichi_dem.model import ContactModel

    pos = np.asarray(pos_nm, float).reshape(-1, 3)
    radii = np.asarray(radii_nm, float).reshape(-1)
    model = ContactModel.from_config(ContactSection(**contact), radii)
    step = time_step_for(model, radii, DemSection())
    snap = Snapshot(pos=pos * 1e-9, radius=radii * 1e-9, box=np.asarray(box_nm) * 1e-9,
                    vel=None if vel is None else np.asarray(vel, float) * 1e3,
                    omega=None if omega is None else np.asarray(omega, float) * 1e12)
    state = dem_state(snap, model, capacity)
    if flags is not None:
        padded = np.zeros(capacity, np.int32)
        padded[: len(flags)] = flags
        state.flags.from_numpy(padded)
    sim = Simulation(state, model, step.dt if dt is None else dt, substrate=substrate,
                     background_damping=background_damping)
    return sim, step


def positions(sim) -> np.ndarray:
    return sim.state.pos.to_numpy()[: sim.state.n].astype(np.float64)


def normal_forces(model, r_i, r_j, gaps, terms):
    """Normal force (kernel units) of resting pairs at nominal gaps, by the kernels' laws."""
    from taichi_dem.dem import _normal_forces

    return _normal_forces(model, np.atleast_1d(np.asarray(r_i, float)), np.atleast_1d(np.asarray(r_j, float)),
                          np.asarray(gaps, float), terms)
