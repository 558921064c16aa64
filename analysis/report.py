"""The analysis of one state as a run stage or `taichi-dem analyze` writes it: porosity (value,
z-profile, film height), pore size distribution, coordination numbers by kind and the resistance
of the particle network (in-plane and through-plane), as a results dict, CSV files, plots and VTK
files in a folder (docs/analysis.md)."""
import contextlib
import logging
from pathlib import Path
from typing import Callable

import numpy as np

from taichi_dem.analysis.contacts import KINDS, coordination, histogram
from taichi_dem.analysis.network import film_resistance
from taichi_dem.analysis.plots import pore_size_distribution as plot_pore_sizes
from taichi_dem.analysis.plots import porosity_profile
from taichi_dem.analysis.pores import distribution_from_counts
from taichi_dem.analysis.porosity import PorosityResult, evaluation_slab, film_porosity, spheres_nm
from taichi_dem.analysis.settings import Settings, settings
from taichi_dem.analysis.thickness_stream import thickness_chunks
from taichi_dem.analysis.voxels import Grid, solid_chunk
from taichi_dem.analysis.vtk_io import ImageStream, write_particles
from taichi_dem.files import write_csv
from taichi_dem.snapshot import Snapshot

log = logging.getLogger("taichi_dem")
GRID_POINTS_PER_S = 1e6  # porosity, pore sizes and their image together, 2 CPU cores (rough; docs/analysis.md)


def analyze(snap: Snapshot, folder: Path, cfg: Settings | None = None,
            progress: Callable[[float], None] | None = None) -> dict:
    """Analyse `snap` with `cfg` (analysis.settings; the defaults when None); writes
    porosity_profile.csv, coordination.csv, the plots and VTK files into `folder` and returns the
    results (SI). progress(fraction): the pore-size grid done."""
    cfg = settings() if cfg is None else cfg
    estimate = grid_estimate(snap, cfg)
    if estimate["points"] > cfg.limits.max_grid:
        raise ValueError(
            f"analysis grid of {estimate['points']:.3g} points ({' x '.join(map(str, estimate['shape']))} at "
            f"analysis.grid_spacing = {cfg.grid_spacing * 1e9:g} nm) needs about "
            f"{estimate['memory_bytes'] / 1e9:.3g} GB "
            f"and {estimate['seconds'] / 3600:.2g} h, above analysis.max_grid_points = {cfg.limits.max_grid:.3g}; "
            "use a coarser analysis.grid_spacing, or raise analysis.max_grid_points")
    por = film_porosity(snap, h=cfg.grid_spacing * 1e9, top_skin=cfg.top_skin * 1e9,
                        height_quantile=cfg.height_quantile, max_chunk_points=cfg.limits.max_chunk)
    write_csv(folder / "porosity_profile.csv", {"z_m": por.z * 1e-9, "porosity": por.profile})
    porosity_profile(folder / "plots" / "porosity_profile.png", por.z, por.profile, por.porosity, por.film_height)
    coord = coordination(snap, cfg.contact_factor)
    counts = coord.pop("per_particle")
    top = int(max(c.max(initial=0) for c in counts.values()))
    write_csv(folder / "coordination.csv", {"coordination": np.arange(top + 1),
                                            **{k: np.bincount(counts[k], minlength=top + 1) for k in KINDS}})
    res = cfg.resistance
    resistance = {} if res is None else {
        d: film_resistance(snap, res.electrical, d, res.rtol, cfg.height_quantile, res.sensor_length, res.sensor_gap,
                           res.solver) for d in res.directions}
    potentials = {f"potential_{d}": r.pop("potential_V") for d, r in resistance.items()}
    pores = (_pore_sizes(snap, cfg, por, folder, progress) if cfg.pore_sizes
             else {"skipped": "analysis.pore_sizes = false"})
    if cfg.vtk:
        write_particles(folder / "vtk" / "particles_analysis.vtp", snap,
                        {"coordination": counts["total"], "coordination_bonded": counts["bonded"],
                         "coordination_heterogeneous": counts["heterogeneous"], **potentials})
    return {"resistance": resistance, "pore_sizes": pores,
            "porosity": {**por.to_dict(), "height_quantile": cfg.height_quantile, "top_skin_m": cfg.top_skin,
                         "definition": "grid points inside no sphere over all grid points, full periodic box "
                                       "laterally, substrate to film height minus the top skin"},
            "coordination": {**coord, "histogram_total": histogram(counts["total"])},
            "grid_estimate": estimate, "particles": snap.n}


def grid_estimate(snap: Snapshot, cfg: Settings) -> dict:
    """The analysis grid before it is filled: its shape and points, the memory it holds at once
    (one byte a point per porosity chunk; about 12 bytes a point of the pore-size grid, whole up
    to max_pore_grid_points) and a rough time at GRID_POINTS_PER_S."""
    h = cfg.grid_spacing * 1e9
    _, top = evaluation_slab(snap, h, cfg.top_skin * 1e9, cfg.height_quantile)
    grid = Grid.over(spheres_nm(snap)[2], (0.0, top), h)
    points = grid.nx * grid.ny * grid.nz
    held = min(points, cfg.limits.max_pore_grid) * 12 if cfg.pore_sizes else min(points, cfg.limits.max_chunk)
    return {"shape": [grid.nx, grid.ny, grid.nz], "points": points, "memory_bytes": held,
            "seconds": points / GRID_POINTS_PER_S}


def _pore_sizes(snap: Snapshot, cfg: Settings, por: PorosityResult, folder: Path,
                progress: Callable[[float], None] | None) -> dict:
    """Local thickness on the porosity grid, whole or streamed along z in chunks of at most
    cfg.limits.max_pore_grid points (`analysis.thickness_stream`); its distributions, CSV, plot
    and `vtk/pore_size.vti` (streamed chunk by chunk; for grids of at most cfg.limits.max_image
    points). Left out, and said so, where the grid holds no solid."""
    grid = por.grid
    pos, radius, box = spheres_nm(snap)
    h = float(np.cbrt(grid.hx * grid.hy * grid.hz))  # the spacings differ by less than h / n
    counts, chunks = np.zeros(1, np.int64), 0
    try:
        write_image = cfg.vtk and grid.nx * grid.ny * grid.nz <= cfg.limits.max_image
        image = ImageStream(folder / "vtk" / "pore_size.vti", "pore_diameter", (grid.nx, grid.ny, grid.nz),
                            (grid.hx * 1e-9, grid.hy * 1e-9, grid.hz * 1e-9),
                            (0.5 * grid.hx * 1e-9, 0.5 * grid.hy * 1e-9, (grid.z0 + 0.5 * grid.hz) * 1e-9))
        with image if write_image else contextlib.nullcontext():
            for _, k1, thickness, part in thickness_chunks(lambda a, b: solid_chunk(pos, radius, box, grid, a, b) == 0,
                                                          (grid.nx, grid.ny, grid.nz), cfg.limits.max_pore_grid):
                counts = np.pad(counts, (0, max(0, len(part) - len(counts))))
                counts[:len(part)] += part
                chunks += 1
                if write_image:
                    image.write(2e-9 * h * np.sqrt(thickness, dtype=np.float32))
                if progress:
                    progress(k1 / grid.nz)
    except ValueError as err:
        log.warning("pore sizes left out: %s", err)
        return {"skipped": str(err)}
    sizes = distribution_from_counts(counts, h, cfg.pore_size_bins)
    write_csv(folder / "pore_sizes.csv", {"diameter_low_m": sizes.edges[:-1] * 1e-9,
                                          "diameter_high_m": sizes.edges[1:] * 1e-9,
                                          "pore_volume_fraction": sizes.volume_fraction, "dV_dlog10d": sizes.volume_density})
    plot_pore_sizes(folder / "plots" / "pore_sizes.png", sizes.edges, sizes.volume_density, sizes.mode)
    image_note = {} if write_image or not cfg.vtk else {"image_skipped": f"{grid.nx * grid.ny * grid.nz} grid points, "
                                                                         f"more than analysis.max_image_points"}
    return {**sizes.to_dict(), "grid_spacing_m": h * 1e-9, "chunks": chunks, **image_note}
