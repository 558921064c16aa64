"""Fewer kernel launches per time step (docs/dem.md, "Steps per launch"): a launch costs about
0.2 ms of Python and dispatch on a CPU whatever the scene, which is the whole step of a
31-particle aggregate and a tenth of a 20,000-particle film's.

`step_launch` makes one launch a step for scenes that fill the machine: the pair forces, the
gather with the walls and the second half kick of this step, then the first half kick and drift
of the next (with the plates' move), as parallel loops of one kernel, returning the largest
displacement since the list was built (the host rebuilds the list before the next launch when it
passes skin/2); a run is its steps + 1 launches, the first drift alone and the last step without
the next drift, so between runs the state is at the end of a step.

`fused_steps` runs up to k whole steps in one launch, on one thread, for small scenes: the plates
advanced at their velocities, then per step the same per-particle and per-pair functions
(`integrate.kick_drift_particle`, `forces.pair_force`, `forces.gather_particle`), so both give
the same numbers bit for bit. The neighbour-list criterion is checked on the device after each
drift: a particle that moved more than skin/2 since the list was built ends the launch there,
the step half done (plate moved, first half kick and drift made), for the host to check the
state and rebuild the list; the next launch resumes the step. Sinter-bridge breaks go to the
device's break log with their step. Kernel units (nm, ps, ag).

`steps_per_launch` chooses k from the scene: all the steps asked for, in launches of at most
`PARTICLE_STEPS` particle-steps, for scenes of at most `MAX_PARTICLES` particles on a CPU; one step
per launch (`step_launch`) otherwise: larger scenes gain more from the parallel loops than they
lose to launches, and on a GPU one thread is slow (benchmarks/gpu_check.py is to measure where
fusing pays there).
"""
import taichi as ti

from taichi_dem.forces import gather_particle, pair_force
from taichi_dem.integrate import kick_drift_particle
from taichi_dem.model import RIGID

MAX_PARTICLES = 2000  # the largest scene `steps_per_launch` fuses on a CPU (benchmarks/dem.py, small scenes)
PARTICLE_STEPS = 1 << 18  # work per launch (about 0.1 s): a launch stays short against progress and Ctrl-C
StepsT = ti.types.vector(3, ti.f64)  # (steps done, 1 when the next step needs a rebuild, time)


def steps_per_launch(setting: int | str, n: int, arch: str, mode: int) -> int:
    """Steps per launch of a scene of n particles: the setting's (an int >= 1), or for "auto" the
    most steps of at most PARTICLE_STEPS particle-steps when the scene has at most MAX_PARTICLES
    particles on a CPU, else 1. The rigid mode steps bodies, not spheres: always 1."""
    if mode == RIGID:
        return 1
    if setting != "auto":
        return int(setting)
    return max(1, PARTICLE_STEPS // max(n, 1)) if arch == "cpu" and n <= MAX_PARTICLES else 1


@ti.func
def advance_plates(W: ti.template(), n_plates, dt):
    """Each of the first n_plates plates moved by its velocity over dt (ps): z += v dt."""
    for r in range(n_plates):
        W.plates[r][0] += W.plates[r][1] * dt


@ti.kernel
def plates_kernel(W: ti.template(), n_plates: ti.i32, dt: ti.f64):
    """`advance_plates` alone (the rigid scheme's step)."""
    advance_plates(W, n_plates, dt)


@ti.kernel
def step_launch(n_pairs: ti.i32, n_gather: ti.i32, n_drift: ti.i32, n_plates: ti.i32, step: ti.i32, S: ti.template(),
                box: ti.types.vector(3, ti.f64), L: ti.template(), B: ti.template(), W: ti.template(),
                force: ti.template(), torque: ti.template(), deepest: ti.template(), M: ti.template(),
                row_start: ti.template(), col_start: ti.template(), col_items: ti.template(),
                pos_at_build: ti.template(), dt: ti.f64,
                terms: ti.template(), sub_terms: ti.template(), plate_terms: ti.template(), walls: ti.template(),
                models: ti.template(), mode: ti.template(), options: ti.template(),
                compensated: ti.template()) -> ti.f64:
    """The pair forces of the first n_pairs pairs (step number `step`), the gather and second
    half kick of the first n_gather particles (against the plates W.plates), the first n_plates
    plates moved, then the first half kick and drift of the first n_drift particles, each a
    parallel loop, over the step dt (0: evaluate the forces only, nothing moves; the half kicks
    damped by the particle's replica's W.decay); returns the largest squared displacement (nm^2)
    of a drifted particle since the list was built."""
    for p in range(n_pairs):
        pair_force(p, S, box, L, B, deepest, step, M, dt, terms, mode, options, compensated)
    for i in range(n_gather):
        gather_particle(i, row_start, col_start, col_items, L, S, W, force, torque, deepest, M,
                        terms, sub_terms, plate_terms, walls, models, dt, dt, compensated)
    advance_plates(W, n_plates, dt)
    moved = ti.cast(0.0, ti.f64)
    for i in range(n_drift):
        ti.atomic_max(moved, kick_drift_particle(i, S.pos, S.pos_lo, S.vel, S.omega, force, torque, S.mass,
                                                 S.inertia, S.flags, dt, W.decay[W.replica[i]], pos_at_build,
                                                 compensated))
    return moved


@ti.kernel
def fused_steps(k: ti.i32, step0: ti.i32, n: ti.i32, n_pairs: ti.i32, n_plates: ti.i32, S: ti.template(),
                box: ti.types.vector(3, ti.f64), L: ti.template(), B: ti.template(), W: ti.template(),
                force: ti.template(), torque: ti.template(), deepest: ti.template(), M: ti.template(),
                row_start: ti.template(), col_start: ti.template(), col_items: ti.template(),
                pos_at_build: ti.template(), time: ti.f64, dt: ti.f64, limit: ti.f64,
                resume: ti.i32, terms: ti.template(), sub_terms: ti.template(),
                plate_terms: ti.template(), walls: ti.template(), models: ti.template(), mode: ti.template(),
                options: ti.template(), compensated: ti.template()) -> StepsT:
    """Up to k velocity-Verlet steps from step number step0 at time `time` (ps), the first
    n_plates plates (W.plates) moving at their velocities, each particle damped by its
    replica's W.decay; stops early when a drift moves a
    particle more than sqrt(limit) (nm; or gives a NaN) from its position at the list's build.
    With `resume` the first step's plate move and drift are already made (the launch before
    stopped there). Returns (whole steps done, 1 when it stopped so, the time after the whole
    steps)."""
    done = 0
    drifted = 0
    first = resume
    t = time
    while done < k and drifted == 0:  # a loop outside any parallel for: one thread
        if first == 0:
            advance_plates(W, n_plates, dt)
            for i in range(n):
                d2 = kick_drift_particle(i, S.pos, S.pos_lo, S.vel, S.omega, force, torque, S.mass, S.inertia,
                                         S.flags, dt, W.decay[W.replica[i]], pos_at_build, compensated)
                if not d2 <= limit:
                    drifted = 1
        first = 0
        if drifted == 0:
            for p in range(n_pairs):
                pair_force(p, S, box, L, B, deepest, step0 + done, M, dt, terms, mode, options, compensated)
            for i in range(n):
                gather_particle(i, row_start, col_start, col_items, L, S, W, force, torque, deepest, M,
                                terms, sub_terms, plate_terms, walls, models, dt, dt, compensated)
            done += 1
            t += dt
    return StepsT([ti.cast(done, ti.f64), ti.cast(drifted, ti.f64), t])
