"""The contact laws of the model, in the order the force kernels sum them (docs/design.md,
"Laws as units"). Adding a law: its module (physics/law.py lists what it declares), one line
here, its docs page (docs/models/) and its tests.

Also here, because it needs every law's keys: the per-component override sections of
`[contact]` and the resolution of a `[contact]` section into one parameter set per component
pair (docs/models/pair_parameters.md).
"""
from __future__ import annotations

from typing import Annotated, Any, Optional

from pydantic import create_model

from taichi_dem.physics import (capillary, damping, electrostatic, hertz, rolling, solvation, tangential,
                                van_der_waals)
from taichi_dem.physics.law import Key, default_convert, product
from taichi_dem.quantity import Section

NORMAL = (hertz, capillary, solvation, van_der_waals, electrostatic, damping)  # normal-force terms, summed in order
FRICTION = (tangential, rolling)  # tangential force and rolling torque of touching DEM spheres
LAWS = NORMAL + FRICTION
SURFACE = capillary.BIT | solvation.BIT | van_der_waals.BIT | electrostatic.BIT  # surface forces: off on a bare plate
CONFIGS = tuple(law.Config for law in LAWS)  # the bases of config.ContactSection
TERMS = {law.NAME: law.BIT for law in LAWS if law.NAME is not None}
COMPONENTS = ("A", "B")
PAIR = "AB"  # the table of the mixed pair


def enabled(law, terms: int) -> bool:
    """Whether the law is compiled in for the bit mask `terms` (a law without a switch always is)."""
    return law.NAME is None or bool(terms & law.BIT)


def fields(law) -> tuple[str, ...]:
    """Names the law contributes to the kernels' pair struct."""
    return getattr(law, "FIELDS", tuple(k.name for k in law.KEYS if k.table))


def keys(*scopes: str) -> dict[str, tuple[Any, Key]]:
    """{key name: (law, Key)} of every law's keys of the given scopes."""
    return {k.name: (law, k) for law in LAWS for k in law.KEYS if k.scope in scopes}


def _check_registry() -> None:
    bits = [law.BIT for law in LAWS if law.NAME is not None]
    names = [f for law in LAWS for f in fields(law)]
    if len(set(bits)) != len(bits) or any(b & (b - 1) for b in bits) or len(set(names)) != len(names):
        raise RuntimeError("physics registry: law bits must be distinct powers of two and pair fields unique")


def override_section(name: str, scopes: tuple[str, ...], doc: str) -> type[Section]:
    """A section of optional overrides of the `[contact]` keys of these scopes, with their types."""
    spec = {}
    for key, (law, _) in keys(*scopes).items():
        info = law.Config.model_fields[key]
        spec[key] = (Optional[Annotated[info.annotation, *info.metadata]], None)
    return create_model(name, __base__=Section, __doc__=doc, **spec)


def component_values(cfg) -> list[dict[str, float]]:
    """SI values of every component and pair key, per component: `[contact]` overlaid with its
    `[contact.A]` / `[contact.B]` table."""
    names = keys("component", "pair")
    out = []
    for c in COMPONENTS:
        values = {name: getattr(cfg, name) for name in names}
        override = getattr(cfg, c)
        if override is not None:
            values.update({k: v for k, v in override.model_dump().items() if v is not None})
        out.append(values)
    return out


def pair_values(cfg) -> list[list[dict[str, float]]]:
    """values[c][d]: the SI value of every key for the pair of components c, d. Run keys as given;
    a component or pair key is the component's own value for c == d (a product rule squares it),
    else mixed by the key's rule, then `[contact.AB]` overrides the mixed pair. Raises ValueError
    naming the key when a rule cannot mix the two values."""
    run = {name: getattr(cfg, name) for name in keys("run")}
    comp = component_values(cfg)
    explicit = {k: v for k, v in cfg.AB.model_dump().items() if v is not None} if cfg.AB is not None else {}
    table: list[list[dict[str, float]]] = []
    for c in range(len(COMPONENTS)):
        row = []
        for d in range(len(COMPONENTS)):
            values = dict(run)
            for name, (_, key) in keys("component", "pair").items():
                a, b = comp[c][name], comp[d][name]
                if key.mix is None:
                    continue
                if c == d and key.mix is not product:
                    values[name] = a
                elif c != d and name in explicit:
                    values[name] = explicit[name]
                else:
                    try:
                        values[name] = key.mix(a, b)
                    except ValueError as exc:
                        raise ValueError(f"{name} of the {COMPONENTS[c]}-{COMPONENTS[d]} pair: {exc}") from None
            row.append(values)
        table.append(row)
    return table


def kernel_values(values: dict[str, float]) -> dict[str, float]:
    """The pair struct's values (kernel units) of one pair's SI values: every law's `convert`, or
    each of its table keys through its dimension (`law.default_convert`)."""
    out: dict[str, float] = {}
    for law in LAWS:
        out.update(law.convert(values) if hasattr(law, "convert") else default_convert(law.KEYS, values))
    return out


_check_registry()
