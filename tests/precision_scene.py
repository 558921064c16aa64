"""Small scenes run in one precision mode, for comparing the modes (each needs its own process).
Every scene runs at the origin and shifted by SHIFT_NM in x (film coordinates of a 2 um box), so
a position resolution that depends on where the particle is shows up as a difference between them.

usage: python precision_scene.py f64|f32|mixed OUT.npz
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

SHIFT_NM = 1980.0
SLOW = 1e-4  # nm/ps = 0.1 m/s


def run_scene(steps: int = 400, shift: float = 0.0) -> dict:
    """A jiggled lattice of 64 adhesive particles with random velocities and spins (full model),
    shifted by `shift` nm in x; positions returned relative to the shift."""
    from dem_helpers import make_sim, positions

    rng = np.random.default_rng(7)
    g = np.arange(4) * 5.05 + 1.0
    pos = np.stack(np.meshgrid(g, g, g + 30.0, indexing="ij"), -1).reshape(-1, 3) + rng.uniform(-0.05, 0.05, (64, 3))
    pos[:, 0] += shift
    radii = rng.uniform(2.3, 2.7, 64)
    sim, _ = make_sim(pos, radii, (20.2, 20.2, 100.0), vel=rng.normal(0, 2e-3, (64, 3)),
                      omega=rng.normal(0, 1e-3, (64, 3)))
    sim.run(steps)
    moved = positions(sim)
    moved[:, 0] -= shift
    return {"pos": moved, "kinetic_energy": sim.kinetic_energy()}


def slow_drift(shift: float, steps: int = 1000) -> float:
    """Distance a free particle at 0.1 m/s covers in `steps` steps at x = shift, over v t."""
    from dem_helpers import make_sim, positions

    sim, _ = make_sim([[shift + 10.0, 50.0, 50.0], [shift + 60.0, 50.0, 50.0]], [2.5, 2.5], vel=[[SLOW, 0, 0], [0, 0, 0]])
    start = positions(sim)[0, 0]
    sim.run(steps)
    return (positions(sim)[0, 0] - start) / (SLOW * steps * sim.dt)


def run_all() -> dict:
    out = {}
    for name, shift in (("origin", 0.0), ("far", SHIFT_NM)):
        scene = run_scene(shift=shift)
        out[f"pos_{name}"], out[f"kinetic_energy_{name}"] = scene["pos"], scene["kinetic_energy"]
        out[f"slow_{name}"] = slow_drift(shift)
    return out


if __name__ == "__main__":
    from taichi_dem.backend import init_backend

    init_backend("cpu", sys.argv[1])
    np.savez(sys.argv[2], **run_all())
