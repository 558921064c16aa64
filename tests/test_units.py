import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from taichi_dem.quantity import QuantitySpec, registry
from taichi_dem.units import Dim, to_kernel, to_si

# (dimension, a pint unit of it, SI value of one kernel unit): independent of units.py
KERNEL_UNIT = {
    Dim.LENGTH: ("nm", 1e-9), Dim.TIME: ("ps", 1e-12), Dim.MASS: ("ag", 1e-21),
    Dim.VELOCITY: ("nm/ps", 1e3), Dim.FORCE: ("ag*nm/ps**2", 1e-6), Dim.ENERGY: ("ag*nm**2/ps**2", 1e-15),
    Dim.PRESSURE: ("ag/nm/ps**2", 1e12), Dim.DENSITY: ("ag/nm**3", 1e6), Dim.INERTIA: ("ag*nm**2", 1e-39),
    Dim.ANGULAR_VELOCITY: ("1/ps", 1e12), Dim.STIFFNESS: ("ag/ps**2", 1e3),
}


@pytest.mark.parametrize("dim", list(KERNEL_UNIT))
def test_kernel_unit_matches_pint(dim):
    unit, si = KERNEL_UNIT[dim]
    q = registry().Quantity(1.0, unit).to_base_units()
    assert q.magnitude == pytest.approx(si, rel=1e-12)
    assert dim.si_per_kernel == pytest.approx(si, rel=1e-12)


@pytest.mark.parametrize("dim", list(Dim))
@settings(deadline=None)
@given(value=st.floats(min_value=-1e30, max_value=1e30, allow_nan=False).filter(lambda v: v == 0 or abs(v) > 1e-200))
def test_round_trip_scalar(dim, value):
    assert to_si(to_kernel(value, dim), dim) == pytest.approx(value, rel=1e-14, abs=1e-300)


def test_round_trip_array():
    x = np.random.default_rng(0).normal(size=(50, 3)) * 1e-9
    np.testing.assert_allclose(to_si(to_kernel(x, Dim.LENGTH), Dim.LENGTH), x, rtol=1e-15)


def test_design_examples():
    # a 5 nm TiO2 particle (density 4230 kg/m^3) weighs ~0.28 ag; 1 nN is 1e-3 kernel units
    mass = 4230.0 * 4 / 3 * np.pi * (2.5e-9) ** 3
    assert to_kernel(mass, Dim.MASS) == pytest.approx(0.2768, rel=1e-3)
    assert to_kernel(1e-9, Dim.FORCE) == pytest.approx(1e-3)
    assert to_kernel(0.5, Dim.VELOCITY) == pytest.approx(5e-4)
    assert to_kernel(10e6, Dim.PRESSURE) == pytest.approx(1e-5)


@pytest.mark.parametrize("text, dim, si", [
    ("5 nm", Dim.LENGTH, 5e-9), ("0.5 m/s", Dim.VELOCITY, 0.5), ("10 MPa", Dim.PRESSURE, 1e7),
    ("0.5 ps", Dim.TIME, 5e-13), ("2.73 nN", Dim.FORCE, 2.73e-9), ("4230 kg/m^3", Dim.DENSITY, 4230.0),
    ("4.23 g/cm^3", Dim.DENSITY, 4230.0), (3e-9, Dim.LENGTH, 3e-9), (7, Dim.TIME, 7.0),
])
def test_quantity_parse(text, dim, si):
    assert QuantitySpec(dim, "x").parse(text) == pytest.approx(si, rel=1e-12)


def test_quantity_format_round_trip():
    spec = QuantitySpec(Dim.PRESSURE, "MPa")
    assert spec.format(1e7) == "10 MPa"
    assert spec.parse(spec.format(1.234567e7)) == pytest.approx(1.234567e7)
