"""One Taichi start per test session (kernel compilation dominates small tests); the offline
cache keeps compiled kernels between sessions."""
import pytest

from tolerance import PRECISION


def pytest_addoption(parser):
    parser.addoption("--regen", action="store_true",
                     help="rewrite the reference curves of tests/data/physics from this build (f64 only) "
                          "instead of comparing with them; review the diff before committing it")


@pytest.fixture(scope="session")
def backend():
    """The session's Taichi backend: CPU, precision from TAICHI_DEM_TEST_PRECISION (f64)."""
    from taichi_dem.backend import init_backend

    return init_backend("cpu", PRECISION, threads=0)
