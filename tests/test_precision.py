"""f32, mixed and f64 agree on a small adhesive scene (each precision runs in its own process:
Taichi is initialised once per process)."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import PRECISION

SCENE = Path(__file__).parent / "precision_scene.py"
# largest position difference to f64 after 400 steps (nm): measured 2e-5 (f32) and 2e-8 (mixed)
TOLERANCE = {"f32": 2e-4, "mixed": 2e-7}


@pytest.mark.skipif(PRECISION != "f64", reason="the reference run is the f64 session")
@pytest.mark.parametrize("precision", ["f32", "mixed"])
def test_precision_modes_agree_with_f64(backend, tmp_path, precision):
    from precision_scene import run_scene

    reference = run_scene()
    out = tmp_path / f"{precision}.npz"
    subprocess.run([sys.executable, str(SCENE), precision, str(out)], check=True, capture_output=True, timeout=600)
    got = np.load(out)
    assert np.abs(got["pos"] - reference["pos"]).max() < TOLERANCE[precision]
    assert float(got["kinetic_energy"]) == pytest.approx(reference["kinetic_energy"], rel=10 * TOLERANCE[precision])
