"""Small DEM scenes for the physical-oracle tests (kernel units: nm, ps, ag)."""
import numpy as np

from taichi_dem.config import ContactSection, DemSection
from taichi_dem.snapshot import Snapshot

CAPACITY = 64  # one field shape for every small scene, so compiled kernels are reused
ELASTIC = dict(capillary=False, solvation=False, damping=False, tangential=False, rolling=False)


def make_sim(pos_nm, radii_nm, box_nm=(100.0, 100.0, 100.0), *, substrate=False, dt=None, vel=None, omega=None,
             flags=None, capacity=CAPACITY, background_damping=0.0, bonds=None, bridge=None, sim_class=None,
             **contact):
    """A Simulation of spheres at pos_nm with nominal radii radii_nm; vel in nm/ps, omega in 1/ps.
    `bonds` (pairs): sinter bridges of r_sb = 0.48 min(R_i, R_j) at their current length, of
    the material `bridge` (a SinterBridgeSection; default the TiO2 one), in the bridges mode.
    `sim_class`: a Simulation subclass to build instead."""
    from taichi_dem.config import SinterBridgeSection
    from taichi_dem.dem import Simulation, dem_state
    from taichi_dem.model import ContactModel
    from taichi_dem.physics.sinter_bridge import BridgeModel, bridge_radius
    from taichi_dem.state import BondTable
    from taichi_dem.time_step import bond_geometry, time_step_for

    pos = np.asarray(pos_nm, float).reshape(-1, 3)
    radii = np.asarray(radii_nm, float).reshape(-1)
    model = ContactModel.from_config(ContactSection(**contact), radii)
    bonds = np.zeros((0, 2), int) if bonds is None else np.asarray(bonds, int).reshape(-1, 2)
    snap = Snapshot(pos=pos * 1e-9, radius=radii * 1e-9, box=np.asarray(box_nm) * 1e-9,
                    vel=None if vel is None else np.asarray(vel, float) * 1e3,
                    omega=None if omega is None else np.asarray(omega, float) * 1e12,
                    bonds=bonds, bond_r=bridge_radius(radii[bonds[:, 0]], radii[bonds[:, 1]]) * 1e-9)
    material = BridgeModel.from_config(bridge or SinterBridgeSection())
    step = time_step_for(model, radii, DemSection(), material, bond_geometry(snap))
    state = dem_state(snap, model, capacity)
    if flags is not None:
        padded = np.zeros(capacity, np.int32)
        padded[: len(flags)] = flags
        state.flags.from_numpy(padded)
    sim = (sim_class or Simulation)(state, model, step.dt if dt is None else dt, substrate=substrate,
                     background_damping=background_damping, bonds=BondTable.from_snapshot(snap, capacity),
                     bridges=material, mode="bridges")
    return sim, step


def positions(sim) -> np.ndarray:
    return sim.state.positions()


def normal_forces(model, r_i, r_j, gaps, terms, c_i=0, c_j=0):
    """Normal force (kernel units) of resting pairs of components c_i, c_j at nominal gaps, by the
    kernels' laws."""
    from taichi_dem.time_step import normal_forces as kernel_normal_forces

    return kernel_normal_forces(model, np.atleast_1d(np.asarray(r_i, float)), np.atleast_1d(np.asarray(r_j, float)),
                          np.asarray(gaps, float), terms, c_i, c_j)
