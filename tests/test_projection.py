"""The z-buffered projection against geometry with known answers: disc areas, hidden and partly
hidden spheres (the lens area of two overlapping discs), periodic wrapping, ties, and the same
image far from the origin."""
import math

import numpy as np
import pytest

from taichi_dem.analysis.projection import project, shaded, side_view, view_axes

A = 10e-9  # sphere radius, m
PIXEL = 0.1e-9


def areas(proj, n):
    """Visible pixel area of each of n particles, m^2."""
    return np.bincount(proj.label[proj.label >= 0], minlength=n) * proj.pixel**2


def lens(d, a, b=None):
    """Overlap area of discs of radii a and b (default a) whose centres are d apart (they cross)."""
    b = a if b is None else b
    return (a * a * math.acos((d * d + a * a - b * b) / (2 * d * a)) + b * b * math.acos((d * d + b * b - a * a) / (2 * d * b))
            - 0.5 * math.sqrt((-d + a + b) * (d + a - b) * (d - a + b) * (d + a + b)))


def test_view_axes_are_orthonormal_and_name_the_side_and_top_views():
    u, v, w = view_axes((0, 1, 0))
    assert np.allclose(u, [1, 0, 0]) and np.allclose(v, [0, 0, 1])
    u, v, w = view_axes((0, 0, -1))
    assert np.allclose(u, [1, 0, 0]) and np.allclose(v, [0, 1, 0])
    u, v, w = view_axes((1, 2, -0.5))
    assert np.allclose(np.array([u, v, w]) @ np.array([u, v, w]).T, np.eye(3))
    assert np.allclose(np.cross(u, v), -w)  # right and up on the image, the viewer looking along w
    with pytest.raises(ValueError, match="not all zero"):
        view_axes((0, 0, 0))


def test_one_sphere_projects_to_its_disc(backend):
    proj = project(np.zeros((1, 3)), np.array([A]), pixel=PIXEL, bounds=(-1.2 * A, 1.2 * A, -1.2 * A, 1.2 * A))
    assert abs(areas(proj, 1)[0] - math.pi * A**2) < 2 * math.pi * A * PIXEL  # one pixel around the rim
    centre = proj.label.shape[0] // 2, proj.label.shape[1] // 2
    assert proj.facing[centre] > 0.999 and proj.depth[centre] < 1e-3 * A  # the nearest point faces the viewer
    rim = proj.facing[proj.label >= 0].min()
    assert rim < 0.2 and np.isinf(proj.depth[proj.label < 0]).all()


def test_a_sphere_behind_another_is_invisible_and_side_by_side_both_show(backend):
    behind = project(np.array([[0, 5 * A, 0], [0, 0, 0.0]]), np.array([A, A]), pixel=PIXEL)  # along +y: 1 in front
    assert set(np.unique(behind.label)) == {-1, 1}
    beside = project(np.array([[0, 0, 0], [2 * A, 0, 0.0]]), np.array([A, A]), pixel=PIXEL)  # touching
    np.testing.assert_allclose(areas(beside, 2), math.pi * A**2, atol=2 * math.pi * A * PIXEL)


@pytest.mark.parametrize("d", [0.3 * A, 1.0 * A, 1.7 * A])
def test_a_partly_hidden_sphere_shows_its_disc_less_the_lens(backend, d):
    proj = project(np.array([[0, 0, 0], [d, 3 * A, 0.0]]), np.array([A, A]), pixel=PIXEL)
    front, back = areas(proj, 2)
    error = 4 * math.pi * A * PIXEL  # the rims of both discs
    assert abs(front - math.pi * A**2) < error
    assert abs(back - (math.pi * A**2 - lens(d, A))) < error


def test_a_larger_sphere_in_front_of_a_small_one(backend):
    """Smallest with largest: a 1 nm sphere beside and behind a 30 nm one."""
    small, big = 1e-9, 30e-9
    pixel = 0.02e-9
    proj = project(np.array([[0, 0, 0], [big, 2 * big, 0.0]]), np.array([big, small]), pixel=pixel)
    front, seen = areas(proj, 2)
    # the small disc's centre is on the big one's rim: the big disc hides a little less than half of it
    assert abs(seen - (math.pi * small**2 - lens(big, big, small))) < 4 * math.pi * small * pixel
    assert abs(front - math.pi * big**2) < 2 * math.pi * big * pixel


def test_periodic_film_wraps_across_the_edge(backend):
    width = 20 * A
    proj = project(np.array([[0.3 * A, 0, 2 * A]]), np.array([A]), bounds=(0, width, 0, 4 * A), period=(width, 0),
                   pixel=PIXEL)
    assert proj.extent[1] == pytest.approx(width) and proj.label.shape[1] * proj.pixel == pytest.approx(width)
    assert abs(areas(proj, 1)[0] - math.pi * A**2) < 2 * math.pi * A * PIXEL
    assert (proj.label[:, -3:] == 0).any() and (proj.label[:, :3] == 0).any()


def test_ties_go_to_the_lowest_index_and_far_from_the_origin_nothing_changes(backend):
    twins = project(np.zeros((2, 3)), np.array([A, A]), pixel=PIXEL)
    assert set(np.unique(twins.label)) == {-1, 0}
    rng = np.random.default_rng(3)
    pos = rng.random((60, 3)) * 200e-9
    radius = rng.uniform(3e-9, 12e-9, 60)
    near = project(pos, radius, (0, 1, 0), pixel=0.5e-9, bounds=(0, 200e-9, 0, 200e-9))
    shift = np.array([1e-3, 2e-3, 1e-3])  # a film 1 mm from the origin: f32 positions would be 100 nm coarse
    far = project(pos + shift, radius, (0, 1, 0), pixel=0.5e-9,
                  bounds=(shift[0], shift[0] + 200e-9, shift[2], shift[2] + 200e-9))
    assert (near.label == far.label).mean() > 0.9999


def test_shaded_image_is_the_particle_colour_lit_from_the_viewer(backend):
    proj = project(np.zeros((1, 3)), np.array([A]), pixel=PIXEL, bounds=(-2 * A, 2 * A, -2 * A, 2 * A))
    image = shaded(proj, np.array([[0.2, 0.4, 0.8]]))
    assert image.shape == proj.label.shape + (3,) and image.dtype == np.uint8
    assert (image[0, 0] == 255).all()  # background
    centre = image[image.shape[0] // 2, image.shape[1] // 2]
    np.testing.assert_allclose(centre, np.array([0.2, 0.4, 0.8]) * 255, atol=2)
    picture, extent = side_view(np.array([[5e-9, 0, 5e-9]]), np.array([2e-9]), 10e-9, 20e-9, np.array([[1.0, 0, 0]]))
    assert extent == pytest.approx((0, 10e-9, 0, 20e-9)) and picture.shape[0] == 2 * picture.shape[1]
    rows = np.flatnonzero((picture[..., 1] < 200).any(axis=1))  # row 0 is the top: the particle in the lower half
    assert rows.min() > picture.shape[0] * 0.6


def test_visibility_psi_and_2d_contacts_of_simple_scenes(backend):
    """Two spheres stacked along the view: one visible, one invisible; a partly hidden sphere's
    visible fraction is its disc less the lens over its disc; psi = 0 keeps every visible
    particle, psi = 1 only the fully visible ones; two touching spheres side by side make one 2D
    contact, heterogeneous when their components differ."""
    from taichi_dem.analysis.projection import accessible, measure_2d

    stacked = project(np.array([[0, 5 * A, 0], [0, 0, 0.0]]), np.array([A, A]), pixel=PIXEL)
    assert list(stacked.visible > 0) == [False, True] and stacked.visible_fraction[1] == 1.0
    d = 1.0 * A
    partly = project(np.array([[0, 0, 0], [d, 3 * A, 0.0], [5 * A, 0, 0]]), np.array([A, A, A]), pixel=PIXEL)
    fraction = partly.visible_fraction
    assert abs(fraction[1] - (1 - lens(d, A) / (math.pi * A**2))) < 4 * 2 / (A / PIXEL)  # the rims, in disc units
    assert list(fraction[[0, 2]]) == [1.0, 1.0]
    assert list(accessible(partly, 0.0)) == [True, True, True]
    assert list(accessible(partly, 1.0)) == [True, False, True]
    assert list(accessible(partly, float(fraction[1]) + 1e-6)) == [True, False, True]
    assert list(accessible(partly, float(fraction[1]))) == [True, True, True]
    with pytest.raises(ValueError, match="between 0 and 1"):
        accessible(partly, 1.5)
    beside = project(np.array([[0, 0, 0], [2 * A, 0, 0.0]]), np.array([A, A]), pixel=PIXEL)
    both = measure_2d(beside.centres, beside.radius, np.array([0, 1]))
    assert both["contacts"] == 1 and both["heterogeneous_contacts"] == 1 and both["coordination"] == 1.0
    assert both["c_het"] == 1.0 and both["c_het_normalised"] == 1.0 and both["clusters"] == 2
    apart = measure_2d(np.array([[0, 0], [2.05 * A, 0]]), np.array([A, A]), np.array([0, 0]))
    assert apart["contacts"] == 0 and apart["clusters"] == 2 and apart["cluster_size"] == 1.0


def test_2d_contacts_and_clusters_against_brute_force(backend):
    """Random discs, some across a periodic edge: the contacts of measure_2d are the pairs whose
    minimum-image distance is within 1.01 (r_i + r_j), counted pair by pair; the clusters are the
    connected groups of one component, found here by a union-find of its own."""
    from taichi_dem.analysis.projection import measure_2d

    rng = np.random.default_rng(5)
    n, period = 300, np.array([200e-9, 150e-9])
    centres = rng.random((n, 2)) * period
    radius = rng.uniform(2e-9, 8e-9, n)
    component = rng.integers(0, 2, n)
    got = measure_2d(centres, radius, component, period=tuple(period))
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i
    contacts = het = 0
    for i in range(n):
        for j in range(i + 1, n):
            d = centres[j] - centres[i]
            d -= period * np.round(d / period)
            if np.hypot(*d) <= 1.01 * (radius[i] + radius[j]):
                contacts += 1
                het += component[i] != component[j]
                if component[i] == component[j]:
                    parent[root(i)] = root(j)
    clusters = len({root(i) for i in range(n)})
    assert (got["contacts"], got["heterogeneous_contacts"], got["clusters"]) == (contacts, het, clusters)
    assert got["c_het"] == pytest.approx(2 * het / n) and got["cluster_size"] == pytest.approx(n / clusters)


def test_tem_image_is_beer_lambert_of_the_thickness(backend):
    """Through a sphere's centre the chord is 2a: the TEM-like pixel there is exp(-2a / lambda);
    the thickness image integrates to the sphere's volume."""
    from taichi_dem.analysis.projection import tem_image

    proj = project(np.zeros((1, 3)), np.array([A]), pixel=PIXEL, bounds=(-1.2 * A, 1.2 * A, -1.2 * A, 1.2 * A))
    centre = proj.label.shape[0] // 2, proj.label.shape[1] // 2
    assert proj.thickness[centre] == pytest.approx(2 * A, rel=1e-3)
    assert proj.thickness.sum() * PIXEL**2 == pytest.approx(4 / 3 * math.pi * A**3, rel=1e-3)
    image = tem_image(proj, 50e-9)
    assert image[image.shape[0] - 1 - centre[0], centre[1]] == round(255 * math.exp(-2 * A / 50e-9))
    assert image[0, 0] == 255
