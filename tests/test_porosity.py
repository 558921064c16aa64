"""Grid porosity against exact volumes, and the contact census of a hand-built cluster."""
import numpy as np
import pytest

from taichi_dem.snapshot import Snapshot


def solid_fraction(pos, radius, box, z_range, h, **kw):
    from taichi_dem.analysis.porosity import porosity_of_spheres

    return 1.0 - porosity_of_spheres(np.asarray(pos, float), np.asarray(radius, float), box, z_range, h, **kw)[0]


def test_isolated_spheres_converge_to_their_volume(backend):
    r = 3.0
    pos = [[5.0, 5.0, 5.0], [15.0, 12.0, 9.0], [8.0, 16.0, 14.0]]
    box, z = (20.0, 20.0), (0.0, 20.0)
    exact = 3 * 4 / 3 * np.pi * r**3 / (20 * 20 * 20)
    errors = [abs(solid_fraction(pos, [r] * 3, box, z, r / k) / exact - 1) for k in (5, 10, 20)]
    assert errors[1] < 0.005 and errors[2] < 0.005
    assert errors[2] <= errors[0]


def test_two_overlapping_spheres_match_the_lens_formula(backend):
    r, d = 4.0, 5.0
    lens = np.pi * (4 * r + d) * (2 * r - d) ** 2 / 12
    exact = (2 * 4 / 3 * np.pi * r**3 - lens) / (20 * 20 * 20)
    got = solid_fraction([[7.5, 10.0, 10.0], [12.5, 10.0, 10.0]], [r, r], (20.0, 20.0), (0.0, 20.0), r / 10)
    assert got == pytest.approx(exact, rel=0.005)


def test_periodic_simple_cubic_lattice_across_the_boundary(backend):
    """Touching spheres of a simple cubic lattice, shifted so that they cross the periodic
    faces in x and y: solid fraction pi/6. The spacings (box / 31, / 61, / 121: about 5, 10
    and 20 points per radius) are not commensurate with the lattice, so the spheres sample the
    grid at different phases, as the spheres of a film do."""
    r, k = 2.0, 3
    a = 2 * r
    g = np.arange(k) * a
    pos = np.stack(np.meshgrid(g + 0.3, g + 1.1, g + r, indexing="ij"), -1).reshape(-1, 3)
    errors = [abs(solid_fraction(pos, [r] * len(pos), (k * a, k * a), (0.0, k * a), k * a / m) / (np.pi / 6) - 1)
              for m in (31, 61, 121)]
    assert errors[1] < 0.005 and errors[2] < 0.005 and errors[2] < errors[0]


def test_chunks_do_not_change_the_result(backend):
    from taichi_dem.analysis.porosity import porosity_of_spheres

    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 30, (40, 3))
    radius = rng.uniform(1, 4, 40)
    whole = porosity_of_spheres(pos, radius, (30.0, 30.0), (0.0, 30.0), 0.5)
    chunked = porosity_of_spheres(pos, radius, (30.0, 30.0), (0.0, 30.0), 0.5, max_chunk_points=3 * 60 * 60 + 7)
    assert whole[0] == chunked[0]
    np.testing.assert_array_equal(whole[2], chunked[2])


def test_film_porosity_of_a_state(backend):
    """A film state: one layer of touching spheres on the substrate, the evaluation slab up to
    their tops (height quantile 1): solid fraction pi/6."""
    from taichi_dem.analysis.porosity import film_porosity

    r, k = 2.0, 4
    g = np.arange(k) * 2 * r + r
    pos = np.stack(np.meshgrid(g, g, [r], indexing="ij"), -1).reshape(-1, 3)
    snap = Snapshot(pos=pos * 1e-9, radius=np.full(len(pos), r) * 1e-9, box=[8 * r * 1e-9, 8 * r * 1e-9, 10e-9])
    result = film_porosity(snap, h=16 / 81, height_quantile=1.0)  # about 10 points per radius
    assert result.film_height == pytest.approx(2 * r)
    assert 1 - result.porosity == pytest.approx(np.pi / 6, rel=0.005)
    assert result.profile.shape == (result.grid.nz,) and result.profile.min() == pytest.approx(1 - np.pi / 4, abs=0.01)
    with pytest.raises(ValueError, match="analysis.top_skin"):
        film_porosity(snap, h=16 / 81, top_skin=4.0, height_quantile=1.0)


def test_coordination_of_a_hand_built_cluster():
    """A bonded chain 0-1-2 (A, A, B), particle 3 (B) touching 2 without a bridge, particle 4 (A)
    touching 0 across the periodic boundary, particle 5 alone; one broken bridge 2-3."""
    from taichi_dem.analysis.contacts import contact_pairs, coordination

    r = 2.5e-9
    pos = np.array([[1.0, 10, 10], [6.0, 10, 10], [11.0, 10, 10], [16.0, 10, 10], [46.0, 10, 10], [25, 30, 30]]) * 1e-9
    snap = Snapshot(pos=pos, radius=np.full(6, r), box=[50e-9, 50e-9, 50e-9], component=[0, 0, 1, 1, 0, 0],
                    bonds=[[0, 1], [1, 2], [2, 3]], bond_intact=[True, True, False], bond_r=np.full(3, 1.2e-9))
    np.testing.assert_array_equal(contact_pairs(snap), [[0, 1], [0, 4], [1, 2], [2, 3]])
    c = coordination(snap)
    assert c["mean"] == {"total": 8 / 6, "bonded": 4 / 6, "non_bonded": 4 / 6, "homogeneous": 6 / 6,
                         "heterogeneous": 2 / 6}
    np.testing.assert_array_equal(c["per_particle"]["total"], [2, 2, 2, 1, 1, 0])
    np.testing.assert_array_equal(c["per_particle"]["heterogeneous"], [0, 1, 1, 0, 0, 0])
    assert c["bridges"] == {"intact": 2, "broken": 1}
