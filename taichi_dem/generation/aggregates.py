"""An ensemble of aggregates from the [aggregates] config: sizes, components, radii, growth,
sinter bridges, and the aggregates laid out on a grid in a box (one state, SI).

Random streams (all from the run seed): aggregate sizes, components, radii and the growth each
have their own, so changing, say, the component fraction does not change the sizes.
"""
from __future__ import annotations

import numpy as np

from taichi_dem.config import AggregatesSection, CountLognormal, CountMobility, CountMonodisperse, RadiusLognormal, \
    RadiusMonodisperse
from taichi_dem.generation.sizes import Distribution, Lognormal, MobilityCounts, Monodisperse, read_table
from taichi_dem.generation.tunable import GrowthParams, grow_aggregates, split_clusters
from taichi_dem.physics.sinter_bridge import bridge_radius
from taichi_dem.snapshot import Snapshot

NM = 1e-9


def radius_distribution(cfg) -> Distribution:
    """Radius distribution in nm."""
    if isinstance(cfg, RadiusLognormal):
        return Lognormal(cfg.geometric_mean / NM, cfg.sigma_g, cfg.min / NM,
                         float("inf") if cfg.max is None else cfg.max / NM)
    if isinstance(cfg, RadiusMonodisperse):
        return Monodisperse(cfg.value / NM)
    return read_table(cfg.table, "primary_radius_nm")


def count_distribution(cfg, radius_cfg=None) -> Distribution:
    """Particles-per-aggregate distribution (`radius_cfg`, the primary-particle radius section:
    the mean radius a mobility distribution converts with when it names none)."""
    if isinstance(cfg, CountMobility):
        diameters = read_table(cfg.table, "mobility_diameter_nm").scaled(NM) if cfg.table is not None else \
            Lognormal(cfg.geometric_mean, cfg.sigma_g, cfg.d_min, float("inf") if cfg.d_max is None else cfg.d_max)
        a = cfg.primary_radius if cfg.primary_radius is not None else mean_radius(radius_cfg)
        return MobilityCounts(diameters, cfg.fractal_dimension, cfg.prefactor, a, float(cfg.min),
                              float("inf") if cfg.max is None else float(cfg.max))
    if isinstance(cfg, CountLognormal):
        return Lognormal(cfg.geometric_mean, cfg.sigma_g, cfg.min,
                         float("inf") if cfg.max is None else cfg.max, integer=True)
    if isinstance(cfg, CountMonodisperse):
        return Monodisperse(cfg.value)
    return read_table(cfg.table, "aggregate_size")


def mean_radius(cfg) -> float:
    """The mean primary-particle radius (m) of a radius section (a large fixed sample for the
    lognormal kind; None: the thesis table)."""
    from taichi_dem.config import RadiusTabulated

    dist = radius_distribution(cfg if cfg is not None else RadiusTabulated())
    return float(dist.sample(np.random.default_rng(0), 200_000).mean()) * NM


def _streams(seed: int) -> dict[str, np.random.Generator]:
    names = ("sizes", "components", "radii")
    return {name: np.random.default_rng([seed, k]) for k, name in enumerate(names)}


def plan(cfg: AggregatesSection, seed: int):
    """Sizes, per-cluster sizes and components, per-particle radii (nm) and components."""
    rng = _streams(seed)
    sizes = count_distribution(cfg.size, cfg.radius).sample(rng["sizes"], cfg.count).astype(np.int64)
    clusters = [split_clusters(int(n), cfg.cluster_size) for n in sizes]
    n_clusters = np.array([len(c) for c in clusters])
    cluster_sizes = np.concatenate(clusters)
    if cfg.components == 1:
        cluster_component = np.zeros(len(cluster_sizes), np.int8)
    elif cfg.mixing == "clusters":  # each PCA cluster is A with probability fraction_a
        cluster_component = (rng["components"].uniform(size=len(cluster_sizes)) >= cfg.fraction_a).astype(np.int8)
    else:  # blend: whole aggregates are A or B
        per_aggregate = (rng["components"].uniform(size=cfg.count) >= cfg.fraction_a).astype(np.int8)
        cluster_component = np.repeat(per_aggregate, n_clusters)
    component = np.repeat(cluster_component, cluster_sizes)
    radius = radius_distribution(cfg.radius).sample(rng["radii"], len(component))
    if cfg.radius_b is not None:
        radius_b = radius_distribution(cfg.radius_b).sample(rng["radii"], len(component))
        radius = np.where(component == 1, radius_b, radius)
    return sizes, clusters, radius, component


def layout(pos_nm: np.ndarray, radius_nm: np.ndarray, sizes: np.ndarray, gap_nm: float):
    """Aggregates (each about its centre of mass) on a cubic grid, `gap_nm` apart at their
    widest; returns positions and the box (nm)."""
    agg = np.repeat(np.arange(len(sizes)), sizes)
    extent = np.zeros(len(sizes))
    np.maximum.at(extent, agg, np.linalg.norm(pos_nm, axis=1) + radius_nm)
    spacing = 2.0 * extent.max() + gap_nm
    side = int(np.ceil(len(sizes) ** (1.0 / 3.0) - 1e-9))
    cell = np.stack(np.unravel_index(np.arange(len(sizes)), (side, side, side), order="F"), axis=1)
    return pos_nm + (cell[agg] + 0.5) * spacing, np.full(3, side * spacing)


def make_diffusive(cfg: AggregatesSection, seed: int, progress=None) -> tuple[Snapshot, dict]:
    """Diffusive DLCA of cfg.diffusive.particles monomers until cfg.count clusters remain."""
    from taichi_dem.generation.diffusive import DiffusionParams, diffuse

    d = cfg.diffusive
    radius = radius_distribution(cfg.radius).sample(_streams(seed)["radii"], d.particles)
    params = DiffusionParams(d.volume_fraction, cfg.count, None if d.step is None else d.step / NM,
                             cfg.placement_factor, cfg.contact_factor, d.max_sweeps, seed)
    snap, stats = diffuse(radius, params, progress)
    return snap, {"restarts": np.zeros(int(snap.aggregate.max()) + 1, np.int64), **stats}


def make_aggregates(cfg: AggregatesSection, seed: int, progress=None) -> tuple[Snapshot, dict]:
    """Grow the configured ensemble; returns the snapshot (SI) and growth statistics."""
    if cfg.method == "diffusive":
        return make_diffusive(cfg, seed, progress)
    sizes, clusters, radius, component = plan(cfg, seed)
    params = GrowthParams(cfg.fractal_dimension, cfg.prefactor, cfg.placement_factor, cfg.overlap_factor,
                          cfg.trials, cfg.max_rounds, cfg.max_restarts, seed)
    pos, bonds, restarts = grow_aggregates(radius, sizes, cfg.cluster_size, params, cfg.contact_factor,
                                           progress)
    pos, box = layout(pos, radius, sizes, gap_nm=4.0 * radius.max() * cfg.contact_factor)
    aggregate = np.repeat(np.arange(len(sizes)), sizes).astype(np.int32)
    cluster = np.repeat(np.arange(sum(len(c) for c in clusters)), np.concatenate(clusters)).astype(np.int32)
    bond_r = bridge_radius(radius[bonds[:, 0]], radius[bonds[:, 1]])
    snap = Snapshot(pos=pos * NM, radius=radius * NM, box=box * NM, component=component,
                    aggregate=aggregate, cluster=cluster, bonds=bonds, bond_r=bond_r * NM,
                    meta={"generator": "tunable", "seed": seed})
    return snap, {"restarts": restarts}
