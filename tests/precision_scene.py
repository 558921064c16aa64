"""A small scene run in one precision mode, for comparing the modes (each needs its own process).

usage: python precision_scene.py f64|f32|mixed OUT.npz
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))


def run_scene(steps: int = 400) -> dict:
    """A jiggled lattice of 64 adhesive particles with random velocities and spins (full model)."""
    from dem_helpers import make_sim, positions

    rng = np.random.default_rng(7)
    g = np.arange(4) * 5.05 + 1.0
    pos = np.stack(np.meshgrid(g, g, g + 30.0, indexing="ij"), -1).reshape(-1, 3) + rng.uniform(-0.05, 0.05, (64, 3))
    radii = rng.uniform(2.3, 2.7, 64)
    sim, _ = make_sim(pos, radii, (20.2, 20.2, 100.0), vel=rng.normal(0, 2e-3, (64, 3)),
                      omega=rng.normal(0, 1e-3, (64, 3)))
    sim.run(steps)
    return {"pos": positions(sim), "kinetic_energy": sim.kinetic_energy()}


if __name__ == "__main__":
    from taichi_dem.backend import init_backend

    init_backend("cpu", sys.argv[1])
    out = run_scene()
    np.savez(sys.argv[2], **out)
