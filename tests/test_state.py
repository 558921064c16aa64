import numpy as np
import pytest

from helpers import make_snapshot

TOL = {"f64": 1e-12, "f32": 1e-6, "mixed": 1e-12}


@pytest.fixture
def snap():
    return make_snapshot(n=30, m=8)


def test_snapshot_round_trip_in_kernel_units(backend, snap):
    from taichi_dem.state import BondTable, ParticleState

    state = ParticleState.from_snapshot(snap, capacity=50)
    bonds = BondTable.from_snapshot(snap)
    assert state.n == 30 and state.capacity == 50
    # kernel units: nm
    np.testing.assert_allclose(state.radius.to_numpy()[:30], snap.radius * 1e9, rtol=TOL[backend.precision])
    back = state.to_snapshot(bonds, meta={"x": 1})
    for key in ("pos", "vel", "omega", "radius"):
        np.testing.assert_allclose(getattr(back, key), getattr(snap, key), rtol=TOL[backend.precision])
    np.testing.assert_array_equal(back.component, snap.component)
    np.testing.assert_array_equal(back.aggregate, snap.aggregate)
    np.testing.assert_array_equal(back.cluster, snap.cluster)
    np.testing.assert_array_equal(back.bonds, snap.bonds)
    np.testing.assert_array_equal(back.bond_intact, snap.bond_intact)
    assert np.isfinite(back.bond_length0).all()
    assert back.meta == {"x": 1}


def test_mass_and_inertia_of_spheres(backend, snap):
    from taichi_dem.state import ParticleState

    state = ParticleState.from_snapshot(snap, density=4230.0)
    r = snap.radius
    m = 4230.0 * 4 / 3 * np.pi * r**3
    np.testing.assert_allclose(state.mass.to_numpy().astype(float) * 1e-21, m, rtol=TOL[backend.precision])
    np.testing.assert_allclose(state.inertia.to_numpy().astype(float) * 1e-39, 0.4 * m * r**2, rtol=TOL[backend.precision])


def test_capacity_is_enforced(backend, snap):
    from taichi_dem.state import CapacityError, ParticleState

    with pytest.raises(CapacityError):
        ParticleState.from_snapshot(snap, capacity=10)


def test_bond_rest_length_uses_minimum_image(backend):
    from taichi_dem.snapshot import Snapshot
    from taichi_dem.state import BondTable

    s = Snapshot(pos=[[0.5e-9, 5e-9, 5e-9], [99.5e-9, 5e-9, 5e-9]], radius=[0.5e-9, 0.5e-9],
                 box=[100e-9, 100e-9, 100e-9], bonds=[[0, 1]], bond_r=[0.24e-9])
    table = BondTable.from_snapshot(s)
    assert table.data.length0.to_numpy()[0] == pytest.approx(1.0, rel=1e-6)  # 1 nm across the boundary
    np.testing.assert_allclose(table.data.normal.to_numpy()[0], [-1.0, 0.0, 0.0], atol=1e-6)
    # a stored rest length wins over the current distance, and survives the round trip
    table = BondTable.from_snapshot(Snapshot(pos=s.pos, radius=s.radius, box=s.box, bonds=s.bonds, bond_r=s.bond_r,
                                             bond_length0=[1.2e-9]))
    assert table.to_arrays()["bond_length0"][0] == pytest.approx(1.2e-9, rel=1e-6)
