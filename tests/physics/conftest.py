"""Physics tests: the contact and bond laws, the integrator and the scenes' oracles, each with a
known answer (a closed form, an independent evaluation, or a reference curve), run in f64 by the
README's test command and in mixed and f32 by CI:

    TAICHI_DEM_TEST_PRECISION=f32 python -m pytest tests/physics

Tolerances depend on the precision through `tolerance.per_precision`. Reference curves live in
tests/data/physics/<name>.csv, as LAMMPS keeps its force-style reference data: the `reference`
fixture compares a curve computed now with the stored one, and `python -m pytest tests/physics
--regen` (f64 only) rewrites them from this build, to be reviewed as a diff. A curve only
records what the code does: each one is also checked against its law's independent evaluation
in the test that computes it, so a reviewed regen cannot bless a wrong law."""
from pathlib import Path

import numpy as np
import pytest

from tolerance import PRECISION

DATA = Path(__file__).parent.parent / "data" / "physics"


class Reference:
    """compare(name, columns, rtol, about) against DATA/<name>.csv, or write it under --regen."""

    def __init__(self, regen: bool):
        if regen and PRECISION != "f64":
            raise pytest.UsageError(f"--regen writes f64 references; this session runs {PRECISION}")
        self.regen = regen
        self.differences: dict[str, tuple[float, str]] = {}  # name: (largest relative difference, its column)

    def compare(self, name: str, columns: dict[str, np.ndarray], rtol: float, about: str,
                common_scale: bool = False) -> dict[str, np.ndarray]:
        """Each column within rtol x its largest stored |value| (`common_scale`: the largest of
        all columns but the first) of the stored curve, the first column (the abscissa) to 1e-9
        of its own; returns the stored columns. `about`: the scene and units, written into the
        file's header."""
        path = DATA / f"{name}.csv"
        got = {k: np.asarray(v, np.float64).ravel() for k, v in columns.items()}
        if self.regen:
            header = f"{about}\nwritten by: python -m pytest tests/physics --regen (f64)\n" + ",".join(got)
            np.savetxt(path, np.column_stack(list(got.values())), delimiter=",", fmt="%.12g", header=header)
            return got
        if not path.is_file():
            pytest.fail(f"{path} is missing: write it with python -m pytest tests/physics --regen")
        names = [line for line in path.read_text().splitlines() if line.startswith("#")][-1][1:].strip().split(",")
        stored = dict(zip(names, np.loadtxt(path, delimiter=",", ndmin=2).T))
        assert list(stored) == list(got), f"{path.name}: columns {list(stored)}, computed {list(got)}"
        table = max(np.abs(v).max() for v in list(stored.values())[1:])
        for k, (key, want) in enumerate(stored.items()):
            scale = (table if common_scale and k else np.abs(want).max()) or 1.0
            limit = 1e-9 * scale if k == 0 else rtol * scale
            if len(got[key]) != len(want):
                pytest.fail(f"{path.name}: {key} has {len(got[key])} rows, the reference {len(want)}")
            error = np.abs(got[key] - want).max()
            if k and error / scale >= self.differences.get(name, (-1.0, ""))[0]:
                self.differences[name] = (error / scale, key)
            assert error <= limit, (f"{path.name}: column {key} differs by {error:.3g} ({error / scale:.3g} of its "
                                    f"largest value; allowed {limit / scale:.3g} in {PRECISION})")
        return stored


_REFERENCE: list[Reference] = []


@pytest.fixture(scope="session")
def reference(request) -> Reference:
    """The reference curves of tests/data/physics (`Reference`)."""
    _REFERENCE.append(Reference(request.config.getoption("--regen")))
    return _REFERENCE[-1]


def pytest_terminal_summary(terminalreporter):
    """The largest difference of each compared curve to its reference, in this precision: what
    the per-precision tolerances are set from."""
    for ref in _REFERENCE:
        if ref.differences:
            terminalreporter.section(f"reference curves, largest relative difference ({PRECISION})")
            for name, (diff, column) in sorted(ref.differences.items()):
                terminalreporter.write_line(f"{name:32s} {diff:10.3g}  ({column})")
