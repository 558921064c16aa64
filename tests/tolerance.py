"""The test session's precision and tolerances stated per precision.

`TAICHI_DEM_TEST_PRECISION` (f64, mixed, f32; default f64) sets the session's backend
(conftest.py): the README's test command runs f64, CI (.ci/run) runs tests/physics in mixed and
f32 as well. A tolerance that depends on the precision is written `per_precision(f64=...,
mixed=..., f32=...)`, each value measured in that precision and stated where it is used.
"""
import os

PRECISION = os.environ.get("TAICHI_DEM_TEST_PRECISION", "f64")
if PRECISION not in ("f64", "mixed", "f32"):
    raise ValueError(f"TAICHI_DEM_TEST_PRECISION={PRECISION!r}: allowed are f64, mixed, f32")
EXACT = PRECISION == "f64"


def per_precision(f64: float, mixed: float, f32: float) -> float:
    """The tolerance of the session's precision."""
    return {"f64": f64, "mixed": mixed, "f32": f32}[PRECISION]
