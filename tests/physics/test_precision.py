"""f32, mixed and f64 agree on a small adhesive scene, at the origin and at film coordinates
(x = 1980 nm) to the same tolerance, and slow motion is not lost far from the origin (each
precision runs in its own process: Taichi is initialised once per process)."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tolerance import PRECISION

SCENE = Path(__file__).parent.parent / "precision_scene.py"
# largest position difference to f64 after 400 steps (nm): measured 5.4e-6 (f32) and 2.0e-7 (mixed)
# at both places; uncompensated f32 positions had 1.2e-4 nm resolution at x = 1980 nm
TOLERANCE = {"f32": 5e-5, "mixed": 1e-6}


@pytest.fixture(scope="module")
def reference(backend):
    from precision_scene import run_all

    return run_all()


@pytest.mark.slow  # three processes, each compiling the DEM: about 90 s
@pytest.mark.skipif(PRECISION != "f64", reason="the reference run is the f64 session")
@pytest.mark.parametrize("precision", ["f32", "mixed"])
def test_precision_modes_agree_with_f64_wherever_the_particles_are(reference, tmp_path, precision):
    out = tmp_path / f"{precision}.npz"
    subprocess.run([sys.executable, str(SCENE), precision, str(out)], check=True, capture_output=True, timeout=600)
    got = np.load(out)
    for where in ("origin", "far"):
        error = np.abs(got[f"pos_{where}"] - reference[f"pos_{where}"]).max()
        assert error < TOLERANCE[precision], where
        assert float(got[f"kinetic_energy_{where}"]) == pytest.approx(reference[f"kinetic_energy_{where}"],
                                                                      rel=10 * TOLERANCE[precision])
        # 0.1 m/s for 1000 steps: uncompensated f32 did not move at all at x = 1980 nm
        assert float(got[f"slow_{where}"]) == pytest.approx(1.0, abs=1e-6), where
    # the f64 reference itself does not depend on the place beyond round-off
    assert np.abs(reference["pos_far"] - reference["pos_origin"]).max() < 1e-8
