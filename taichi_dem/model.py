"""Static parameters of the DEM: the contact model of a run, in kernel units, with the switches
that decide which terms the force kernels compile (docs/dem.md).

`ContactModel.from_config` converts the `[contact]` section once; kernels receive
`ContactModel.fields(dt)` (0-d Taichi struct fields of scalars) and the capillary table, and the `terms`
bit mask as a compile-time constant.
"""
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import taichi as ti

from taichi_dem import fieldpool
from taichi_dem.config import ContactSection
from taichi_dem.physics.adhesion import CLASS_LIMITS_NM, CapillaryTable
from taichi_dem.units import Dim, to_kernel

CAPILLARY, SOLVATION, VDW, DAMPING, TANGENTIAL, ROLLING = 1, 2, 4, 8, 16, 32
ADHESION = CAPILLARY | SOLVATION | VDW
SINGLE, BRIDGES, RIGID = 0, 1, 2  # model modes (compile-time switch of the pair kernel)
MODES = {"single": SINGLE, "bridges": BRIDGES, "rigid": RIGID}
# A dry contact (relative_humidity = 0, capillary off) still calibrates k_n from the meniscus
# force at contact (forces.repulsion_stiffness), which is the same at every humidity of the flat
# start of the data tables (surface tension and water layer constant up to RH 0.12); it is taken
# at this humidity, the dry limit.
DRY_CALIBRATION_RH = 0.01
TERM_NAMES = {"capillary": CAPILLARY, "solvation": SOLVATION, "van_der_waals": VDW, "damping": DAMPING,
              "tangential": TANGENTIAL, "rolling": ROLLING}

ParamsT = ti.types.struct(
    water_shell=ti.f64, contact_shell=ti.f64, delta_h=ti.f64, water_layer=ti.f64,
    class_limit_0=ti.f64, class_limit_1=ti.f64, class_limit_2=ti.f64,
    solv_const=ti.f64, solv_slope=ti.f64, solv_period=ti.f64, solv_min_gap=ti.f64,
    gamma_n=ti.f64, tau_s=ti.f64, slip_length=ti.f64, tau_r=ti.f64,
    hamaker=ti.f64, vdw_min_gap=ti.f64, vdw_cutoff=ti.f64, reach=ti.f64, dt=ti.f64)
GridT = ti.types.struct(s_lo=ti.f64, ns=ti.i32, r_lo=ti.f64, dlogr=ti.f64, nr=ti.i32)


@dataclass(frozen=True)
class ContactModel:
    """The non-bonded model of one run. Lengths nm, forces ag nm/ps^2, stresses ag/(nm ps^2)."""

    terms: int
    density: float  # ag/nm^3, of the DEM sphere
    water_shell: float
    contact_shell: float
    solv_const: float
    solv_slope: float  # force per nm
    solv_period: float
    solv_min_gap: float
    gamma_n: float  # ag/(nm^2 ps)
    tau_s: float
    slip_length: float
    tau_r: float
    hamaker: float
    vdw_min_gap: float
    vdw_cutoff: float
    table: CapillaryTable

    @classmethod
    def from_config(cls, cfg: ContactSection, radii_nm: np.ndarray, walls: bool = True) -> "ContactModel":
        """The model for the nominal radii present (nm): the capillary table spans their range."""
        terms = sum(bit for name, bit in TERM_NAMES.items() if getattr(cfg, name))
        length = lambda v: to_kernel(v, Dim.LENGTH)  # noqa: E731
        water_shell = length(cfg.water_shell)
        radii_nm = np.asarray(radii_nm, float)
        rh = cfg.relative_humidity or DRY_CALIBRATION_RH  # dry (no capillary term): k_n in the dry limit
        table = _capillary_table(float(radii_nm.min()), float(radii_nm.max()), rh, water_shell,
                                 length(cfg.table_gap_step), cfg.table_radius_nodes, walls)
        return cls(terms=terms, density=to_kernel(cfg.density, Dim.DENSITY), water_shell=water_shell,
                   contact_shell=length(cfg.contact_shell), solv_const=to_kernel(cfg.solvation_force, Dim.FORCE),
                   solv_slope=to_kernel(cfg.solvation_force_slope, Dim.STIFFNESS),
                   solv_period=length(cfg.solvation_period), solv_min_gap=length(cfg.solvation_min_gap),
                   gamma_n=to_kernel(cfg.damping_coefficient, Dim.DAMPING),
                   tau_s=to_kernel(cfg.shear_strength, Dim.PRESSURE), slip_length=length(cfg.slip_length),
                   tau_r=to_kernel(cfg.rolling_strength, Dim.PRESSURE),
                   hamaker=to_kernel(cfg.hamaker, Dim.ENERGY), vdw_min_gap=length(cfg.vdw_min_gap),
                   vdw_cutoff=length(cfg.vdw_cutoff), table=table)

    @property
    def delta_h(self) -> float:
        """DEM overlap at the nominal centre distance (nm)."""
        return 2.0 * self.contact_shell

    @property
    def reach(self) -> float:
        """Interaction range beyond the nominal contact (nm): the longest capillary bridge and,
        with van der Waals, its cutoff (core gap) in nominal-gap terms."""
        reach = self.table.grid.range
        if self.terms & VDW:
            reach = max(reach, self.vdw_cutoff - 2.0 * self.water_shell)
        return reach

    @property
    def max_overlap(self) -> float:
        """DEM overlap at which the cores touch (nm): beyond it a contact has run away."""
        return self.delta_h + 2.0 * self.water_shell

    def mass(self, radius_nm):
        """Mass (ag) of particles of nominal radius R: density x the DEM sphere of R + contact_shell."""
        return self.density * 4.0 / 3.0 * np.pi * (np.asarray(radius_nm) + self.contact_shell) ** 3

    def inertia(self, radius_nm):
        """Moment of inertia (ag nm^2) of the solid DEM sphere."""
        return 0.4 * self.mass(radius_nm) * (np.asarray(radius_nm) + self.contact_shell) ** 2

    def params(self, dt: float):
        """Kernel parameter struct for time step dt (ps)."""
        return ParamsT(
            water_shell=self.water_shell, contact_shell=self.contact_shell, delta_h=self.delta_h,
            water_layer=self.table.water, class_limit_0=CLASS_LIMITS_NM[0], class_limit_1=CLASS_LIMITS_NM[1],
            class_limit_2=CLASS_LIMITS_NM[2], solv_const=self.solv_const, solv_slope=self.solv_slope,
            solv_period=self.solv_period, solv_min_gap=self.solv_min_gap, gamma_n=self.gamma_n,
            tau_s=self.tau_s, slip_length=self.slip_length, tau_r=self.tau_r,
            hamaker=self.hamaker, vdw_min_gap=self.vdw_min_gap, vdw_cutoff=self.vdw_cutoff,
            reach=self.reach, dt=float(dt))

    def grid(self):
        """Kernel struct of the capillary table axes."""
        g = self.table.grid
        return GridT(s_lo=g.s_lo, ns=g.ns, r_lo=g.r_lo, dlogr=g.dlogr, nr=g.nr)

    def fields(self, owner: object, dt: float):
        """(params, grid): 0-d struct fields holding `params(dt)` and `grid()`, as the kernels take
        them, pooled for `owner` (`fieldpool`)."""
        params, grid = fieldpool.field(owner, "model.params", ParamsT, ()), fieldpool.field(owner, "model.grid", GridT, ())
        params[None] = self.params(dt)
        grid[None] = self.grid()
        return params, grid

    def enabled(self) -> list[str]:
        """Names of the switched-on terms (repulsion is always on)."""
        return ["repulsion"] + [name for name, bit in TERM_NAMES.items() if self.terms & bit]


@lru_cache(maxsize=8)
def _capillary_table(r_min: float, r_max: float, rh: float, water_shell: float, gap_step: float, nodes: int,
                     walls: bool) -> CapillaryTable:
    """The table spans the smallest to the largest radius only, so models of the same size range
    share one (building it takes about a second)."""
    return CapillaryTable(np.array([r_min, r_max]), rh, water_shell, gap_step, nodes, walls)
