"""Random polydisperse particle set: the stand-in structure of the quick start until aggregates
and films exist. Set-up glue in numpy (vectorised, no per-particle loop), seeded."""
from __future__ import annotations

import numpy as np

from taichi_dem.config import ParticlesSection
from taichi_dem.snapshot import Snapshot


def random_particles(cfg: ParticlesSection, seed: int) -> Snapshot:
    """Centres uniform in the box (x, y periodic; z in [0, box_z)), radii lognormal with geometric
    mean cfg.radius_median and geometric standard deviation cfg.radius_sigma_g, clipped to
    [radius_min, radius_max]; with two components, each particle is A with probability fraction_a.
    Overlaps are allowed. All SI."""
    rng = np.random.default_rng(seed)
    n = cfg.count
    box = np.asarray(cfg.box, dtype=np.float64)
    pos = rng.uniform(0.0, 1.0, size=(n, 3)) * box
    radius = cfg.radius_median * np.exp(np.log(cfg.radius_sigma_g) * rng.standard_normal(n))
    radius = np.clip(radius, cfg.radius_min, cfg.radius_max)
    component = np.zeros(n, np.int8)
    if cfg.components == 2:
        component = (rng.uniform(size=n) >= cfg.fraction_a).astype(np.int8)
    return Snapshot(pos=pos, radius=radius, box=box, component=component,
                    meta={"generator": "random_particles", "seed": seed})
