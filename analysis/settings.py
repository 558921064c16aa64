"""What `analyze` computes and how finely, as plain frozen dataclasses in SI (docs/analysis.md).

The analysis takes these, not a config section: a run converts its `[analysis]` section (and the
contact shell of its `[contact]` section, which sets the resistor network's contact circles) with
`settings(section, contact_shell)`; a notebook calls `settings(grid_spacing=0.5e-9, ...)`, which
starts from the validated defaults of the config and replaces the fields named."""
import dataclasses
from dataclasses import dataclass
from typing import Any

from taichi_dem.analysis.network import Electrical


@dataclass(frozen=True)
class Resistance:
    """The resistor network's electrical model and its solve (analysis.network.film_resistance):
    the directions to solve ("in_plane", "through_plane"), the relative residual, the sensor's
    electrode length and gap (m) and the solver ("auto", "amg", "direct")."""

    electrical: Electrical
    directions: tuple[str, ...]
    rtol: float
    sensor_length: float
    sensor_gap: float
    solver: str


@dataclass(frozen=True)
class Limits:
    """Grid sizes in points: filled at once by the porosity (max_chunk), held at once by the pore
    sizes (max_pore_grid; streamed along z above), written as vtk/pore_size.vti (max_image), and
    refused before anything is filled (max_grid)."""

    max_chunk: int
    max_pore_grid: int
    max_image: int
    max_grid: int


@dataclass(frozen=True)
class Settings:
    """Grid spacing and top skin (m), the film-height quantile of the particle tops, the contact
    factor on nominal radii, whether to compute pore sizes (and in how many bins) and write VTK
    files, the resistance (None: not computed) and the grid limits."""

    grid_spacing: float
    top_skin: float
    height_quantile: float
    contact_factor: float
    pore_sizes: bool
    pore_size_bins: int
    vtk: bool
    resistance: Resistance | None
    limits: Limits


def settings(section: Any = None, contact_shell: float | None = None, **changes: Any) -> Settings:
    """Settings of an `[analysis]` config section (`taichi_dem.config.AnalysisSection`; its
    defaults when None) and the run's contact shell (m; the config's default when None), with
    `changes` replacing fields of the result (SI, as Settings names them)."""
    from taichi_dem.config import AnalysisSection, ContactSection

    a = AnalysisSection() if section is None else section
    shell = ContactSection().contact_shell if contact_shell is None else contact_shell
    r = a.resistance
    factor = changes.get("contact_factor", a.contact_factor)  # the network's electrodes use the same rule
    electrical = Electrical(r.resistivity_a, r.resistivity_b, r.tunnel_resistance, 1.0 / r.tunnel_decay_length,
                            r.tunnel_range, factor, shell)
    resistance = Resistance(electrical, tuple(r.directions), r.rtol, r.sensor_length, r.sensor_gap, r.solver)
    limits = Limits(a.max_chunk_points, a.max_pore_grid_points, a.max_image_points, a.max_grid_points)
    made = Settings(a.grid_spacing, a.top_skin, a.height_quantile, a.contact_factor, a.pore_sizes, a.pore_size_bins,
                    a.vtk, resistance if r.enabled else None, limits)
    return dataclasses.replace(made, **changes)
