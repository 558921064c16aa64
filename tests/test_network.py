"""Resistor-network oracles for analysis.network."""
import numpy as np
import pytest

from taichi_dem.analysis.network import Electrical, film_resistance, solve
from taichi_dem.snapshot import Snapshot


def lattice(n):
    """Edges of an n x n x n cubic lattice of unit resistors; node (i, j, k) = (i n + j) n + k."""
    idx = np.arange(n**3).reshape(n, n, n)
    edges = [np.column_stack([np.delete(idx, -1, axis=a).ravel(), np.delete(idx, 0, axis=a).ravel()]) for a in range(3)]
    return idx, np.concatenate(edges)


def test_cubic_lattice_between_opposite_faces():
    n = 20
    idx, edges = lattice(n)
    sol = solve(n**3, edges, np.ones(len(edges)), idx[0].ravel(), idx[-1].ravel(), rtol=1e-13)
    assert sol.conductance == pytest.approx(n**2 / (n - 1), rel=1e-10)
    assert sol.current_out == pytest.approx(sol.current_in, rel=1e-10)


def random_connected_graph(n, extra, rng):
    tree = np.column_stack([np.arange(1, n), rng.integers(0, np.arange(1, n))])
    more = rng.integers(0, n, (extra, 2))
    more = more[more[:, 0] != more[:, 1]]
    return np.concatenate([tree, more])


def test_fosters_theorem_on_a_random_graph():
    """sum over edges of g_e R_eff(e) = nodes - 1."""
    rng = np.random.default_rng(3)
    n = 40
    edges = random_connected_graph(n, 50, rng)
    g = 10 ** rng.uniform(-2, 2, len(edges))
    total = sum(g_e / solve(n, edges, g, [a], [b], rtol=1e-13).conductance for (a, b), g_e in zip(edges, g))
    assert total == pytest.approx(n - 1, rel=1e-8)


def test_floating_clusters_and_twelve_decades_of_conductance():
    rng = np.random.default_rng(5)
    n = 600
    edges = random_connected_graph(n, 900, rng)
    floating = np.array([[n, n + 1], [n + 1, n + 2], [n + 3, n + 4]])  # two clusters touching nothing
    edges = np.concatenate([edges, floating])
    g = 10 ** rng.uniform(-6, 6, len(edges))
    amg = solve(n + 5, edges, g, [0, 1], [n - 1], rtol=1e-12)
    direct = solve(n + 5, edges, g, [0, 1], [n - 1], method="direct")
    assert np.isfinite(amg.conductance) and amg.residual < 1e-12
    assert amg.current_out == pytest.approx(amg.current_in, rel=1e-8)
    assert amg.conductance == pytest.approx(direct.conductance, rel=1e-8)
    assert not amg.connected[n:].any() and np.isnan(amg.potential[n:]).all()


def test_amg_agrees_with_the_direct_solver_on_small_networks():
    rng = np.random.default_rng(11)
    for n in (5, 30, 200):
        edges = random_connected_graph(n, 2 * n, rng)
        g = rng.uniform(0.1, 10, len(edges))
        a = solve(n, edges, g, [0], [n - 1], rtol=1e-13)
        b = solve(n, edges, g, [0], [n - 1], method="direct")
        assert a.conductance == pytest.approx(b.conductance, rel=1e-9)
        np.testing.assert_allclose(a.potential, b.potential, atol=1e-9)


def chain(n, r=2.5e-9, r_sb=1.2e-9, gap_end=0.9):
    """n bonded touching spheres along x; the first touches the plane x = 0, the last x = L."""
    x = gap_end * r + 2 * r * np.arange(n)
    length = x[-1] + gap_end * r
    pos = np.column_stack([x, np.full(n, 10e-9), np.full(n, 5e-9)])
    bonds = np.column_stack([np.arange(n - 1), np.arange(1, n)])
    return Snapshot(pos=pos, radius=np.full(n, r), box=[length, 20e-9, 20e-9], bonds=bonds,
                    bond_r=np.full(n - 1, r_sb))


def test_chain_of_bonded_spheres_is_the_series_resistance():
    n, r, r_sb, rho = 12, 2.5e-9, 1.2e-9, 2.0
    out = film_resistance(chain(n, r, r_sb), Electrical(resistivity_a=rho))
    half = rho / (np.pi * r)
    expected = 2 * n * half + (n - 1) * rho / (2 * r_sb)
    assert out["percolating"] and out["resistance_ohm"] == pytest.approx(expected, rel=1e-9)
    assert out["edges"] == {"bridges": n - 1, "contacts": 0, "tunnelling": 0}  # the wrap-around contact is cut
    box = chain(n).box
    assert out["sheet_resistance_ohm"] == pytest.approx(expected * box[1] / box[0])
    assert out["fraction_carrying_current"] == 1.0 and out["current_balance"] < 1e-9
    amg = film_resistance(chain(n, r, r_sb), Electrical(resistivity_a=rho), method="amg", rtol=1e-13)
    assert out["solver"] == "auto" and amg["resistance_ohm"] == pytest.approx(expected, rel=1e-9)


def test_broken_chain_does_not_percolate():
    snap = chain(8)
    broken = Snapshot(pos=snap.pos, radius=snap.radius, box=snap.box, bonds=snap.bonds,
                      bond_r=snap.bond_r, bond_intact=np.arange(7) != 3)
    moved = broken.pos.copy()
    moved[4:, 0] += 1e-9  # the broken bridge opens a 1 nm gap: no contact, no tunnelling
    snap = Snapshot(pos=moved, radius=broken.radius, box=broken.box + [1e-9, 0, 0], bonds=broken.bonds,
                    bond_r=broken.bond_r, bond_intact=broken.bond_intact)
    out = film_resistance(snap, Electrical())
    assert not out["percolating"] and out["resistance_ohm"] == float("inf") and out["conductance_S"] == 0.0
    tunnel = film_resistance(snap, Electrical(tunnel_range=1.5e-9, tunnel_r0=1e6, tunnel_kappa=1e9))
    assert tunnel["percolating"] and tunnel["edges"]["tunnelling"] == 1
    assert tunnel["resistance_ohm"] > 1e6 * np.exp(2 * 1e9 * 1e-9)


def test_through_plane_uses_the_plate_only_when_it_touches_the_film():
    n, r, r_sb, rho = 6, 2.5e-9, 1.2e-9, 1.0
    z = r + 2 * r * np.arange(n)  # a vertical bonded column standing on the substrate
    pos = np.column_stack([np.full(n, 10e-9), np.full(n, 10e-9), z])
    bonds = np.column_stack([np.arange(n - 1), np.arange(1, n)])
    expected = 2 * n * rho / (np.pi * r) + (n - 1) * rho / (2 * r_sb)
    for plate_z, resistance in ((z[-1] + r, expected), (z[-1] + r + 5e-9, expected)):  # pressed, lifted off
        snap = Snapshot(pos=pos, radius=np.full(n, r), box=[20e-9, 20e-9, 60e-9], bonds=bonds,
                        bond_r=np.full(n - 1, r_sb), plate_z=plate_z)
        out = film_resistance(snap, Electrical(resistivity_a=rho), "through_plane")
        assert out["percolating"] and out["resistance_ohm"] == pytest.approx(resistance, rel=1e-9)


def test_every_intact_bridge_is_an_edge_however_stretched():
    """A chain whose middle bridge is stretched by 5 % of its rest length (0.25 nm, below the
    7.5 % at which it breaks): it still conducts through the bridge (the contact search used to
    reach only 2 x 0.01 R_max and dropped it)."""
    n, r, r_sb, rho = 6, 2.5e-9, 1.2e-9, 1.0
    snap = chain(n, r, r_sb)
    pos = snap.pos.copy()
    pos[3:, 0] += 0.05 * 2 * r
    stretched = Snapshot(pos=pos, radius=snap.radius, box=snap.box + [0.05 * 2 * r, 0, 0], bonds=snap.bonds,
                         bond_r=snap.bond_r)
    out = film_resistance(stretched, Electrical(resistivity_a=rho))
    expected = 2 * n * rho / (np.pi * r) + (n - 1) * rho / (2 * r_sb)
    assert out["percolating"] and out["edges"]["bridges"] == n - 1
    assert out["resistance_ohm"] == pytest.approx(expected, rel=1e-9)


def test_contact_circle_is_the_dem_contact():
    """Three resting 5 nm particles in a row (centre distance 2R, no bridges): the DEM spheres of
    radius R + 0.075 nm meet in circles of radius sqrt(2.575^2 - 2.5^2) nm = 0.617 nm."""
    r, rho = 2.5e-9, 1.0
    pos = np.column_stack([(0.9 + 2 * np.arange(3)) * r, np.full(3, 10e-9), np.full(3, 5e-9)])
    snap = Snapshot(pos=pos, radius=np.full(3, r), box=[5.8 * r, 20e-9, 20e-9])
    out = film_resistance(snap, Electrical(resistivity_a=rho))
    a = np.sqrt((r + 0.075e-9) ** 2 - r**2)
    assert a == pytest.approx(0.617e-9, rel=1e-3)
    assert out["edges"] == {"bridges": 0, "contacts": 2, "tunnelling": 0}
    assert out["resistance_ohm"] == pytest.approx(6 * rho / (np.pi * r) + 2 * rho / (2 * a), rel=1e-9)
    apart = pos.copy()
    apart[1:, 0] += 0.16e-9  # the DEM spheres of 0 and 1 no longer meet
    snap = Snapshot(pos=apart, radius=snap.radius, box=snap.box + [0.16e-9, 0, 0])
    assert not film_resistance(snap, Electrical(resistivity_a=rho))["percolating"]
