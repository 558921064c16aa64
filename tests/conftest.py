"""One Taichi start per test session (kernel compilation dominates small tests); the offline
cache keeps compiled kernels between sessions."""
import pytest

from tolerance import PRECISION


@pytest.fixture(scope="session")
def backend():
    """The session's Taichi backend: CPU, precision from TAICHI_DEM_TEST_PRECISION (f64)."""
    from taichi_dem.backend import init_backend

    return init_backend("cpu", PRECISION, threads=0)
