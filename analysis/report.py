"""The analysis of one state as a run stage or `taichi-dem analyze` writes it: porosity (value,
z-profile, film height), coordination numbers by kind and the resistance of the particle network
(in-plane and through-plane), as a results dict, CSV files and a plot in a folder (DESIGN.md
section 6)."""
from pathlib import Path

import numpy as np

from analysis.contacts import KINDS, coordination, histogram
from analysis.network import Electrical, film_resistance
from analysis.plots import porosity_profile
from analysis.porosity import film_porosity
from taichi_dem.config import AnalysisSection
from taichi_dem.files import write_csv
from taichi_dem.snapshot import Snapshot


def analyze(snap: Snapshot, cfg: AnalysisSection, folder: Path) -> dict:
    """Analyse `snap`; writes porosity_profile.csv, coordination.csv and plots/porosity_profile.png
    into `folder` and returns the results (SI)."""
    por = film_porosity(snap, h=cfg.grid_spacing * 1e9, top_skin=cfg.top_skin * 1e9,
                        height_quantile=cfg.height_quantile, max_chunk_points=cfg.max_chunk_points)
    write_csv(folder / "porosity_profile.csv", {"z_m": por.z * 1e-9, "porosity": por.profile})
    porosity_profile(folder / "plots" / "porosity_profile.png", por.z, por.profile, por.porosity, por.film_height)
    coord = coordination(snap, cfg.contact_factor)
    counts = coord.pop("per_particle")
    top = int(max(c.max(initial=0) for c in counts.values()))
    write_csv(folder / "coordination.csv", {"coordination": np.arange(top + 1),
                                            **{k: np.bincount(counts[k], minlength=top + 1) for k in KINDS}})
    res = cfg.resistance
    electrical = Electrical(res.resistivity_a, res.resistivity_b, res.tunnel_resistance, 1.0 / res.tunnel_decay_length,
                            res.tunnel_range, cfg.contact_factor)
    resistance = {d: film_resistance(snap, electrical, d, res.rtol, cfg.height_quantile, res.sensor_length,
                                     res.sensor_gap) for d in res.directions} if res.enabled else {}
    return {"resistance": resistance,
            "porosity": {**por.to_dict(), "height_quantile": cfg.height_quantile, "top_skin_m": cfg.top_skin,
                         "definition": "grid points inside no sphere over all grid points, full periodic box "
                                       "laterally, substrate to film height minus the top skin"},
            "coordination": {**coord, "histogram_total": histogram(counts["total"])},
            "particles": snap.n}
