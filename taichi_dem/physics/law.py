"""What a contact law unit declares, and the mixing rules of per-component parameters
(docs/design.md, "Laws as units"; docs/models/pair_parameters.md).

A law is one module of `taichi_dem.physics` (registered in `physics/registry.py`) holding:

- `NAME`: its config switch in `[contact]` (None: always on) and `BIT`, its bit in the compile-time
  `terms` mask;
- `Config`: a pydantic section mixed into `[contact]`, with the switch and the law's keys;
- `KEYS`: how each key is resolved and converted (`Key`);
- optionally `convert(values)`: SI values of one component pair -> the law's kernel parameters
  (without it: each table key through its dimension, `default_convert`), and `FIELDS`, the names
  it returns (without it: the table keys);
- its `@ti.func`: `normal(c, P, M)` for a normal-force term (c the `ContactT` of the contact,
  P the pair's parameter struct, M the model's fields) or the friction functions;
- optionally `idle(values)`: why the law exerts no force with one pair's SI values (say a zero
  coefficient), None where it can; a law idle in every pair present is not compiled
  (`model.ContactModel.from_config`);
- optionally `CUTOFF`, the key of the core gap it is cut at (the neighbour list reaches it), and
  a time-step spring (`tangential.spring`, `rolling.spring`; normal laws enter the time step
  through the sampled normal force).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Literal

from taichi_dem.units import Dim, to_kernel

Scope = Literal["run", "component", "pair"]


def arithmetic(a: float, b: float) -> float:
    """(a + b) / 2: lengths (the Lorentz rule), damping."""
    return 0.5 * (a + b)


def geometric(a: float, b: float) -> float:
    """sign sqrt(a b) of two values of one sign: energies and forces (Berthelot; A_12 ~
    sqrt(A_11 A_22) for Hamaker constants). Values of opposite sign have no geometric mean."""
    if a * b < 0.0:
        raise ValueError(f"the geometric mean of {a:g} and {b:g} (opposite signs) is undefined: give the pair's "
                         "value explicitly in [contact.AB]")
    return math.copysign(math.sqrt(a * b), a + b)


def harmonic(a: float, b: float) -> float:
    """2 a b / (a + b): strengths (the weaker solid dominates, as springs in series)."""
    return 2.0 * a * b / (a + b) if a + b != 0.0 else 0.0


def product(a: float, b: float) -> float:
    """a b: a pair value that is the product of two component properties (surface potentials)."""
    return a * b


@dataclass(frozen=True)
class Key:
    """One config key of a law. scope "run": one value for the run; "component": may be given
    per component ([contact.A], [contact.B]); "pair": also for the A-B pair ([contact.AB]).
    `mix` makes the pair value of a component or pair key from the two components' values;
    `table`: the key is a field of the kernels' pair struct (else used on the host only)."""

    name: str
    dim: Dim
    scope: Scope = "pair"
    mix: Callable[[float, float], float] | None = None
    table: bool = True

    def __post_init__(self):
        if self.scope != "run" and self.table and self.mix is None:
            raise ValueError(f"key {self.name}: a per-component table key needs a mixing rule")


def default_convert(keys: tuple[Key, ...], values: dict[str, float]) -> dict[str, float]:
    """Kernel values of the table keys: each SI value through its dimension."""
    return {k.name: to_kernel(values[k.name], k.dim) for k in keys if k.table}
