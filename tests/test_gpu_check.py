"""benchmarks/gpu_check.py on the CPU backend (until a GPU machine runs it): the film it builds, the
rows it reports, and the arch-to-arch difference it prints, here the same arch twice, which must be
zero (the DEM is deterministic)."""
import sys
from pathlib import Path

import pytest

from tolerance import PRECISION

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))


@pytest.mark.slow
def test_gpu_check_runs_on_the_cpu_backend(backend, tmp_path):
    import gpu_check

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    rows = gpu_check.worker("cpu", PRECISION, [3000], 20, str(tmp_path / "a"))
    rows += gpu_check.worker("cpu", PRECISION, [3000], 20, str(tmp_path / "b"))
    gpu_check.differences(rows)
    first, second = rows
    assert 2500 < first["particles"] < 3500 and first["bridges"] > first["particles"] / 2
    assert first["particle_steps_per_s"] > 0 and first["peak_host_memory_MiB"] > 0
    assert second["vs_arch"] == "cpu" and second["max_dx_radii"] == 0.0
