"""Frames of a DEM scene: the simulation at regular steps, for time series and pictures
(docs/viewing.md).

A scene given a `FrameSink` asks it once for its interval in steps (`FrameSink.every`, from the
time step), steps so that every multiple of it is a step it stops at, and hands the sink a
`Frame` there, at its start and at its end. A Frame reads the simulation lazily: only what the
sink asks for is copied off the device, so a sink that skips a frame costs nothing. Everything
a Frame returns is SI. The sinks that write files live in `taichi_dem.analysis.frames`; the
engine never imports them.
"""
from __future__ import annotations

import math
from functools import cached_property
from typing import Callable, Protocol

import numpy as np

from taichi_dem.physics.sinter_bridge import COMPRESSION_BREAKS
from taichi_dem.snapshot import Snapshot
from taichi_dem.units import Dim, to_si

CONTACT_FACTOR = 1.01  # the contact rule of the analysis (docs/analysis.md)


class Frame:
    """The simulation `sim` of scene `scene` (e.g. "compaction") at its current step, in `phase`;
    `run`: the index of the scene's run (a compaction series' pressure). `sim`: a scene of one
    (`dem.Simulation`) or a replica (`dem.ReplicaView`)."""

    def __init__(self, sim, scene: str, phase: str, run: int = 0):
        self.sim, self.scene, self.phase, self.run = sim, scene, phase, int(run)
        self.step = int(sim.steps)
        self.time_s = to_si(sim.time, Dim.TIME)
        plate = sim.plate
        self.plate_z_m = to_si(plate.z, Dim.LENGTH) if plate is not None and math.isfinite(plate.z) else math.nan

    @cached_property
    def snapshot(self) -> Snapshot:
        """The state with its bridges (`Simulation.snapshot`)."""
        return self.sim.snapshot(meta={"scene": self.scene, "phase": self.phase})

    @cached_property
    def pos_m(self) -> np.ndarray:
        """(N, 3) positions, m (without the rest of `snapshot`)."""
        return to_si(self.sim.positions(), Dim.LENGTH)

    @cached_property
    def radius_m(self) -> np.ndarray:
        """(N,) radii, m."""
        return to_si(self.sim.radii(), Dim.LENGTH)

    @cached_property
    def force_N(self) -> np.ndarray:
        """(N, 3) net force on each particle from contacts, bridges and walls, N."""
        return to_si(self.sim.forces(), Dim.FORCE)

    @cached_property
    def coordination(self) -> np.ndarray:
        """(N,) particles within CONTACT_FACTOR x (R_i + R_j) of each particle."""
        pairs = self.sim.touching(CONTACT_FACTOR)
        return np.bincount(pairs.reshape(-1), minlength=len(self.radius_m)).astype(np.int32)

    @cached_property
    def bond_stresses(self) -> dict[str, np.ndarray]:
        """Per bridge, Pa (docs/models/sinter_bridge.md): `axial_stress_Pa` -F_n / A (tension > 0),
        `bending_stress_Pa` |M_b| r_sb / I, `shear_stress_Pa` |F_s| / A + |M_t| r_sb / J, their
        ratios to the strengths as the break criteria take them, `tensile_ratio` (axial +
        bending) / sigma_c (|axial| with compression_breaks) and `shear_ratio` shear / tau_c (a
        bridge breaks when one passes 1), and `broken_time_s` (scene time, s; NaN while intact
        and for bridges broken before the scene). A broken bridge carries no stress: NaN."""
        sim = self.sim
        data = sim.bond_columns(("f_n", "f_s", "m_b", "m_t", "r_sb"))
        n = len(data["r_sb"])
        r = data["r_sb"]
        area, second = np.pi * r**2, 0.25 * np.pi * r**4
        axial = -data["f_n"] / area
        bending = np.linalg.norm(data["m_b"], axis=1) * r / second
        shear = np.linalg.norm(data["f_s"], axis=1) / area + np.abs(data["m_t"]) * r / (2.0 * second)
        params = sim.bparams[None]
        fibre = (np.abs(axial) if sim.bond_options & COMPRESSION_BREAKS else axial) + bending
        out = {"axial_stress_Pa": axial, "bending_stress_Pa": bending, "shear_stress_Pa": shear,
               "tensile_ratio": fibre / float(params.sigma_c), "shear_ratio": shear / float(params.tau_c)}
        broken = ~sim.intact()
        out = {k: to_si(np.where(broken, np.nan, v), Dim.PRESSURE) if k.endswith("_Pa") else np.where(broken, np.nan, v)
               for k, v in out.items()}
        breaks = sim.breaks()
        out["broken_time_s"] = np.full(n, np.nan)
        out["broken_time_s"][breaks["bond"]] = breaks["time_s"]
        return out


class FrameSink(Protocol):
    """What a scene hands its frames to."""

    def every(self, dt_s: float) -> int:
        """Steps between frames for a time step of dt_s seconds (>= 1)."""

    def __call__(self, frame: Frame) -> None:
        """Take (or skip) one frame."""


def advance(sim, steps: int, every: tuple[int, ...], at: Callable[[], None], check: bool = True) -> float:
    """Run `steps` steps of `sim`, stopping at each multiple of every interval in `every` (0:
    none) to call `at()`; the state is checked at the end when `check`. Stopping changes
    nothing in the integration. Returns the largest DEM overlap (nm) the checks saw in these
    steps (`Simulation.take_overlap`)."""
    sim.take_overlap()
    while steps > 0:
        chunk = min([steps] + [e - sim.steps % e for e in every if e])
        steps -= chunk
        sim.run(chunk, check=check and steps == 0)
        if any(e and sim.steps % e == 0 for e in every):
            at()
    return sim.take_overlap()
