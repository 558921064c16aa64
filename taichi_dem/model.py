"""The contact model of a run in kernel units: the laws the config enables (`terms`, a compile-time
bit mask), one parameter set per component pair, the shape struct and the capillary table
(docs/design.md, "Laws as units"; the laws in physics/, listed in physics/registry.py).

`ContactModel.from_config` resolves and converts the `[contact]` section once, for the components
present, and compiles only the laws that can act there: a law switched off, or idle (a zero
coefficient, `law.idle`) in every pair of the components present, is left out of `terms`, and
one component present makes the model `uniform` (the kernels read one parameter set);
`ContactModel.report` says, per law, whether it is compiled and why. The kernels take
`ContactModel.fields(owner)`, a `ModelFields` handle of pooled fields: the pair table
`pairs[c_i, c_j]` (a struct of every law's parameters), the shape struct and the table.
"""
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple, Sequence

import numpy as np
import taichi as ti
from taichi.lang.field import Field

from taichi_dem import fieldpool
from taichi_dem.config import ContactSection
from taichi_dem.physics import registry
from taichi_dem.physics.capillary import CLASS_LIMITS_NM, DRY_CALIBRATION_RH, CapillaryTable, GridT
from taichi_dem.physics.geometry import ShapeT
from taichi_dem.units import Dim, to_kernel

TERM_NAMES = registry.TERMS
CAPILLARY, SOLVATION, VDW, DAMPING, TANGENTIAL, ROLLING, ELECTROSTATIC = (
    TERM_NAMES[name] for name in ("capillary", "solvation", "van_der_waals", "damping", "tangential", "rolling",
                                  "electrostatic"))
SINGLE, BRIDGES, RIGID = 0, 1, 2  # model modes (compile-time switch of the pair kernel)
MODES = {"single": SINGLE, "bridges": BRIDGES, "rigid": RIGID}
N_COMPONENTS = len(registry.COMPONENTS)
PairT = ti.types.struct(**{name: ti.f64 for law in registry.LAWS for name in registry.fields(law)})


class ModelFields(NamedTuple):
    """What the kernels read of the model (a template argument: kernels compile once per set of
    pooled fields). `uniform`: every pair has the same parameters, so the kernels read pairs[0, 0]
    and no components."""

    pairs: Field
    shape: Field
    table: Field
    grid: Field
    uniform: bool


class Term(NamedTuple):
    """One part of the compiled model: its name, whether it is compiled, and why (or why not)."""

    name: str
    compiled: bool
    why: str

    def line(self) -> str:
        return f"{self.name}: {'compiled' if self.compiled else 'not compiled'} ({self.why})"


@dataclass(frozen=True)
class ContactModel:
    """The non-bonded model of one run. Lengths nm, forces ag nm/ps^2, stresses ag/(nm ps^2).
    `kernel[c][d]`: the pair struct's values of components c, d; `density[c]` (ag/nm^3) of the
    DEM spheres of component c."""

    terms: int
    kernel: tuple[tuple[dict, ...], ...]
    density: tuple[float, ...]
    water_shell: float
    contact_shell: float
    reach: float  # interaction range beyond the nominal contact (nm), over every pair
    table: CapillaryTable
    on_bonded: bool = False  # the laws act on bonded pairs too (contact.on_bonded)
    report: tuple[Term, ...] = ()  # per law: compiled or not, and why

    @classmethod
    def from_config(cls, cfg: ContactSection, radii_nm: np.ndarray, walls: bool = True,
                    components: Sequence[int] | None = None) -> "ContactModel":
        """The model for the nominal radii (nm) and the components (indices; None: both) present:
        the capillary table spans the radii; with one component every pair entry holds that
        component's parameters (`uniform`); the laws idle in every pair present are left out."""
        present = sorted({int(c) for c in components}) if components is not None else list(range(N_COMPONENTS))
        if not present or not set(present) <= set(range(N_COMPONENTS)):
            raise ValueError(f"components {present}: allowed indices {list(range(N_COMPONENTS))}")
        values = registry.pair_values(cfg)
        if len(present) == 1:  # one parameter set: the kernels read pairs[0, 0]
            only = values[present[0]][present[0]]
            values = [[only] * N_COMPONENTS for _ in range(N_COMPONENTS)]
        terms, report = _compiled_terms(cfg, [values[c][d] for c in present for d in present])
        length = lambda v: to_kernel(v, Dim.LENGTH)  # noqa: E731
        water_shell = length(cfg.water_shell)
        radii_nm = np.asarray(radii_nm, float)
        rh = cfg.relative_humidity or DRY_CALIBRATION_RH  # dry (no capillary term): k_n in the dry limit
        table = _capillary_table(float(radii_nm.min()), float(radii_nm.max()), rh, water_shell,
                                 length(cfg.table_gap_step), cfg.table_radius_nodes, walls)
        reach = table.grid.range  # the longest meniscus; a law with a core-gap CUTOFF reaches that
        for law in registry.NORMAL:
            if registry.enabled(law, terms) and hasattr(law, "CUTOFF"):
                reach = max([reach] + [length(v[law.CUTOFF]) - 2.0 * water_shell for row in values for v in row])
        density = [to_kernel(v["density"], Dim.DENSITY) for v in registry.component_values(cfg)]
        if len(present) == 1:
            density = [density[present[0]]] * N_COMPONENTS
        kernel = tuple(tuple(registry.kernel_values(v) for v in row) for row in values)
        if len(present) == 1:
            table_term = Term("pair table", False, f"only component {registry.COMPONENTS[present[0]]} present")
        elif _uniform(kernel, density):
            table_term = Term("pair table", False, "A and B have the same parameters")
        else:
            table_term = Term("pair table", True, "components A and B present")
        return cls(terms=terms, kernel=kernel, density=tuple(density), water_shell=water_shell,
                   contact_shell=length(cfg.contact_shell), reach=reach, table=table, on_bonded=cfg.on_bonded,
                   report=(*report, table_term))

    @property
    def delta_h(self) -> float:
        """DEM overlap at the nominal centre distance (nm)."""
        return 2.0 * self.contact_shell

    @property
    def core_contact_overlap(self) -> float:
        """DEM overlap at which the cores touch (nm): beyond it a contact has run away."""
        return self.delta_h + 2.0 * self.water_shell

    @property
    def uniform(self) -> bool:
        """Whether every component pair has the same parameters (and every component the same density)."""
        return _uniform(self.kernel, self.density)

    def pair(self, c: int = 0, d: int = 0) -> dict:
        """Kernel parameters of the pair of components c, d."""
        return self.kernel[c][d]

    def mass(self, radius_nm, component=0):
        """Mass (ag) of particles of nominal radius R and component: density x the DEM sphere of R + contact_shell."""
        density = np.asarray(self.density)[np.asarray(component)]
        return density * 4.0 / 3.0 * np.pi * (np.asarray(radius_nm) + self.contact_shell) ** 3

    def inertia(self, radius_nm, component=0):
        """Moment of inertia (ag nm^2) of the solid DEM sphere."""
        return 0.4 * self.mass(radius_nm, component) * (np.asarray(radius_nm) + self.contact_shell) ** 2

    def shape(self):
        """Kernel struct of the per-run geometry (`geometry.ShapeT`)."""
        return ShapeT(water_shell=self.water_shell, contact_shell=self.contact_shell, delta_h=self.delta_h,
                      water_layer=self.table.water, class_limit_0=CLASS_LIMITS_NM[0],
                      class_limit_1=CLASS_LIMITS_NM[1], class_limit_2=CLASS_LIMITS_NM[2], reach=self.reach)

    def grid(self):
        """Kernel struct of the capillary table axes."""
        g = self.table.grid
        return GridT(s_lo=g.s_lo, ns=g.ns, r_lo=g.r_lo, dlogr=g.dlogr, nr=g.nr)

    def fields(self, owner: object) -> ModelFields:
        """The kernels' handle, its fields pooled for `owner` (`fieldpool`) and filled."""
        pairs = fieldpool.field(owner, "model.pairs", PairT, (N_COMPONENTS, N_COMPONENTS))
        shape = fieldpool.field(owner, "model.shape", ShapeT, ())
        grid = fieldpool.field(owner, "model.grid", GridT, ())
        for c in range(N_COMPONENTS):
            for d in range(N_COMPONENTS):
                pairs[c, d] = PairT(**self.kernel[c][d])
        shape[None] = self.shape()
        grid[None] = self.grid()
        return ModelFields(pairs, shape, self.table.values, grid, self.uniform)

    def enabled(self) -> list[str]:
        """Names of the switched-on terms (repulsion is always on)."""
        return ["repulsion"] + [name for name, bit in TERM_NAMES.items() if self.terms & bit]


def _uniform(kernel, density) -> bool:
    """Whether every pair entry holds the same parameters and every component the same density."""
    first = kernel[0][0]
    return all(v == first for row in kernel for v in row) and len(set(density)) == 1


def _compiled_terms(cfg: ContactSection, pairs: list[dict[str, float]]) -> tuple[int, tuple[Term, ...]]:
    """The bit mask of the laws to compile for these pairs' SI values, and why each is or is
    not: a switched law is compiled when its switch is on and it can act in at least one pair
    (`law.idle`)."""
    terms, report = 0, [Term("repulsion", True, "always: the DEM spheres' Hertz repulsion")]
    for law in registry.LAWS:
        if law.NAME is None:
            continue
        if not getattr(cfg, law.NAME):
            report.append(Term(law.NAME, False, f"contact.{law.NAME} = false"))
            continue
        idle = {law.idle(v) for v in pairs} if hasattr(law, "idle") else {None}
        if None in idle:
            terms |= law.BIT
            report.append(Term(law.NAME, True, _acts(law.NAME, cfg)))
        else:
            report.append(Term(law.NAME, False, f"{' and '.join(sorted(idle))} in every pair present: no force"))
    return terms, tuple(report)


def _acts(name: str, cfg: ContactSection) -> str:
    """Why a compiled law is there (its switch, and the value that sets its strength)."""
    detail = {"capillary": f"relative_humidity = {cfg.relative_humidity:g}",
              "damping": f"damping_coefficient = {cfg.damping_coefficient:g} N s/m^3",
              "van_der_waals": f"hamaker = {cfg.hamaker:g} J"}.get(name)
    return f"contact.{name} = true" + (f", {detail}" if detail else "")


@lru_cache(maxsize=8)
def _capillary_table(r_min: float, r_max: float, rh: float, water_shell: float, gap_step: float, nodes: int,
                     walls: bool) -> CapillaryTable:
    """The table spans the smallest to the largest radius only, so models of the same size range
    share one (building it takes about a second)."""
    return CapillaryTable(np.array([r_min, r_max]), rh, water_shell, gap_step, nodes, walls)
