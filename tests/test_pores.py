"""Pore size distribution (local thickness) against exact pore sizes and PoreSpy."""
import numpy as np
import pytest

from scipy import ndimage

from taichi_dem.analysis.distance import squared_distance
from taichi_dem.analysis.pores import (containing_ball, cover, distribution_from_counts, local_thickness, pore_size_distribution,
                            squared_thickness_counts)
from taichi_dem.analysis.thickness_stream import radius_bound, streamed_thickness, thickness_chunks


def ball(n, radius, centre=None):
    g = np.indices((n, n, n)) - (np.array(centre)[:, None, None, None] if centre is not None else n // 2)
    return (g**2).sum(0) <= radius**2


def scipy_squared_distance(pore, periodic_xy, solid_below):
    """scipy's exact EDT with periodic images laid out by padding and the substrate as a solid plane."""
    nx, ny, _ = pore.shape
    padded = np.pad(pore, ((nx, nx), (ny, ny), (0, 0)), mode="wrap") if periodic_xy else pore
    if solid_below:
        padded = np.concatenate([np.zeros((*padded.shape[:2], 1), bool), padded], axis=2)
    d2 = np.rint(ndimage.distance_transform_edt(padded) ** 2).astype(np.int64)
    d2 = d2[:, :, 1:] if solid_below else d2
    return d2[nx:2 * nx, ny:2 * ny] if periodic_xy else d2


def brute_force_cover(d2, periodic_xy):
    """Squared local thickness by definition: every pore point c is the centre of the lattice ball
    |v - c|^2 < d2[c] (with all its periodic images); a point takes the largest d2[c] covering it."""
    shape = np.array(d2.shape)
    v = np.indices(d2.shape).reshape(3, -1).T
    reach = int(np.ceil(np.sqrt(d2.max())))
    shifts = [(0, 0)]
    if periodic_xy:
        mx, my = (-(-reach // n) for n in shape[:2])
        shifts = [(a, b) for a in range(-mx, mx + 1) for b in range(-my, my + 1)]
    best = np.zeros(len(v), np.int64)
    flat = d2.ravel()
    for c in np.flatnonzero(flat):
        for a, b in shifts:
            inside = ((v - v[c] - np.array([a * shape[0], b * shape[1], 0])) ** 2).sum(1) < flat[c]
            best[inside] = np.maximum(best[inside], flat[c])
    return best.reshape(d2.shape)


@pytest.mark.parametrize("shape, periodic, below, solid", [((13, 11, 9), False, False, 0.02), ((12, 9, 14), True, True, 0.03),
                                                         ((7, 10, 12), True, False, 0.004), ((5, 6, 30), False, True, 0.01)])
def test_distance_and_covering_are_exact(backend, shape, periodic, below, solid):
    """The Taichi EDT equals scipy's exactly; the covering equals the covering by every ball
    (solid points stay 0), including balls wider than the periodic box."""
    pore = np.random.default_rng(sum(shape)).random(shape) > solid
    d2 = squared_distance(pore, periodic, below)
    assert np.array_equal(d2, scipy_squared_distance(pore, periodic, below))
    thickness = cover(d2, periodic)
    assert np.array_equal(thickness, brute_force_cover(d2, periodic))
    assert np.all(thickness[~pore] == 0) and np.all(thickness[pore] >= d2[pore])


@pytest.mark.parametrize("periodic", [True, False])
@pytest.mark.parametrize("pore", [lambda: slits_pore((5, 6, 24), [7, 4, 6], 1),
                                  lambda: spheres_pore(np.array([14, 12, 16]), 6, (2.0, 3.5), 5),
                                  lambda: np.random.default_rng(7).random((1, 9, 11)) > 0.05,
                                  lambda: np.random.default_rng(8).random((2, 2, 13)) > 0.1],
                         ids=["slits", "spheres", "one-slice", "two-by-two"])
def test_covering_with_ties_and_thin_periodic_boxes(backend, pore, periodic):
    """Equal distances along a slit's mid-plane, sphere pores, and periodic boxes one or two
    points wide (a face neighbour is the point itself, or the same point on both sides): the
    covering, which lets a ball skip the half-space its later neighbours cover, stays exact."""
    pore = pore()
    d2 = squared_distance(pore, periodic, True)
    assert np.array_equal(cover(d2, periodic), brute_force_cover(d2, periodic))


@pytest.mark.parametrize("shape", [(9, 8, 5), (10, 7, 4)])
def test_distance_to_the_nearest_periodic_image(backend, shape):
    """One solid point in a periodic box: every distance is to its nearest image, up to half a period."""
    pore = np.ones(shape, bool)
    pore[1, 2, 3] = False
    d2 = squared_distance(pore, periodic_xy=True, solid_below=False)
    g = np.indices(shape)
    dx, dy = ((g[a] - c + n // 2) % n - n // 2 for a, c, n in ((0, 1, shape[0]), (1, 2, shape[1])))
    assert np.array_equal(d2, dx**2 + dy**2 + (g[2] - 3) ** 2)
    assert np.array_equal(cover(d2, True), brute_force_cover(d2, True))


def spheres_pore(shape, count, radius_range, seed):
    """Pore space (bool) of random spheres in a grid, laterally periodic."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 1, (count, 3)) * shape
    radii = rng.uniform(*radius_range, count)
    g = np.indices(shape).reshape(3, -1).T + 0.5
    solid = np.zeros(len(g), bool)
    for c, r in zip(centres, radii):
        d = g - c
        d[:, :2] -= np.round(d[:, :2] / shape[:2]) * shape[:2]
        solid |= (d**2).sum(1) <= r * r
    return ~solid.reshape(shape)


def slits_pore(shape, widths, wall):
    """Horizontal slits of the given widths (slices) between solid walls `wall` slices thick: the
    distances run along z, so a chunk that cut a wall off would see the next one."""
    pore = np.zeros(shape, bool)
    z0 = wall
    for width in widths:
        pore[:, :, z0:z0 + width] = True
        z0 += width + wall
    return pore


@pytest.mark.parametrize("pore", [spheres_pore(np.array([18, 16, 90]), 60, (2.0, 4.0), 3),
                                  slits_pore((6, 7, 90), [13, 9, 13, 11, 13, 8, 13], 2)], ids=["spheres", "slits"])
def test_streamed_chunks_equal_the_whole_grid(backend, pore):
    """Pore sizes streamed along z (bounded memory) are the whole grid's, point by point, for
    chunks down to one slice, much thinner than the pores."""
    nx, ny, nz = pore.shape
    d2 = squared_distance(pore, True, True)
    whole = cover(d2, True)
    for slices in (1, 7, 13, 29, 40):  # chunk boundaries at different depths in the pores
        parts = list(thickness_chunks(lambda a, b: pore[:, :, a:b], pore.shape, nx * ny * slices, True, True))
        assert [(k0, k1) for k0, k1, _, _ in parts] == [(k, min(k + slices, nz)) for k in range(0, nz, slices)]
        assert np.array_equal(np.concatenate([t for _, _, t, _ in parts], axis=2), whole)
        for _, _, t, counts in parts:  # the points each ball covers first, counted by the covering
            assert np.array_equal(counts[1:], np.bincount(t.ravel(), minlength=len(counts))[1:])
    bound = radius_bound(lambda a, b: pore[:, :, a:b], pore.shape, nx * ny * 20, True, True)
    largest = np.sqrt(d2.max(axis=(0, 1)))  # over each slice
    assert (largest <= bound).all() and (bound <= largest.max() + 2 * np.sqrt(3) * 5 + 2).all()
    too_small = int(np.sqrt(d2.max())) - 1  # a bound below the largest radius is caught, never used
    with pytest.raises(ValueError, match="beyond the bound"):
        list(streamed_thickness(lambda a, b: pore[:, :, a:b], pore.shape, 10, True, True, reach=too_small))


def test_distribution_from_counts_is_exact():
    """Counts per squared thickness: the median, mean and point fractions of the diameters themselves."""
    thickness = np.array([0, 0, 1, 1, 1, 4, 4, 9, 16, 16, 16, 16])
    sizes = distribution_from_counts(squared_thickness_counts(thickness), h=0.5, bins=8)
    d = 2 * 0.5 * np.sqrt(thickness[thickness > 0])
    assert sizes.mean == pytest.approx(d.mean()) and sizes.median == np.sort(d)[(len(d) - 1) // 2]
    assert sizes.volume_fraction.sum() == pytest.approx(1.0) and sizes.mode == pytest.approx(4.0, rel=0.1)


def test_containing_ball_table_against_enumeration():
    """smin[t - 1, s]: the least s' whose lattice ball about a neighbour holds the ball of s."""
    smin = containing_ball(60)
    g = np.indices((17, 17, 17)).reshape(3, -1).T - 8
    for s in range(1, 61):
        ball = g[(g**2).sum(1) < s]
        for t, delta in enumerate([(1, 0, 0), (1, 1, 0), (1, 1, 1)]):
            assert smin[t, s] == ((ball - np.array(delta)) ** 2).sum(1).max() + 1


def test_a_grid_without_solid_is_refused(backend):
    with pytest.raises(ValueError, match="no solid"):
        local_thickness(np.ones((6, 6, 6), bool), periodic_xy=True, solid_below=False)


@pytest.mark.parametrize("width", [4, 9])
def test_slit_pore_has_its_width(backend, width):
    pore = np.zeros((24, 24, 40), bool)
    pore[:, :, 10:10 + width] = True
    d = 2 * local_thickness(pore, solid_below=False)[pore]
    assert np.all(np.abs(d - width) <= 1.0)


def test_spherical_cavity_has_its_diameter(backend):
    pore = ball(41, 12)
    d = 2 * local_thickness(pore, periodic_xy=False, solid_below=False)[pore]
    assert np.all(np.abs(d - 24) <= 1.0)


def test_ink_bottle_cavity_keeps_its_size(backend):
    """A cavity of radius 10 behind a neck of radius 2: the cavity reads 20, the neck about 4."""
    n = 48
    pore = ball(n, 10, (24, 24, 20))
    neck = (np.indices((n, n, n))[0] - 24) ** 2 + (np.indices((n, n, n))[1] - 24) ** 2 <= 2**2
    neck &= np.indices((n, n, n))[2] >= 20
    pore |= neck
    d = 2 * local_thickness(pore, periodic_xy=False, solid_below=False)
    assert np.all(np.abs(d[ball(n, 10, (24, 24, 20))] - 20) <= 1.0)
    far_neck = neck & (np.indices((n, n, n))[2] > 34)
    assert np.all(np.abs(d[far_neck] - 4) <= 1.0)


def test_pore_across_the_periodic_boundary_is_one_pore(backend):
    """A cavity centred on the x = 0 face: periodic, it is whole; open, it would read as two halves."""
    n = 40
    pore = ball(n, 8, (0, 20, 20)) | ball(n, 8, (n, 20, 20))
    d = 2 * local_thickness(pore, periodic_xy=True, solid_below=False)[pore]
    assert np.all(np.abs(d - 16) <= 1.0)


def test_agrees_with_porespy_local_thickness(backend):
    """PoreSpy quantises radii to whole sizes (rounding down); the exact values lie within one
    grid spacing of its values and no lower."""
    import porespy as ps

    im = ps.generators.blobs([48, 48, 48], porosity=0.7, blobiness=1, seed=1)
    ours = local_thickness(im, periodic_xy=False, solid_below=False)[im]
    theirs = ps.filters.local_thickness(im)[im]
    diff = ours - theirs
    assert np.mean(np.abs(diff) <= 1.0) > 0.9 and np.mean(diff) > -0.05
    assert abs(np.mean(ours) - np.mean(theirs)) < 1.0


def test_distributions_of_a_two_size_pore_space(backend):
    """Two cavities of diameter 12 and 24: the volume mode is the big one, the median lies between."""
    n = 64
    pore = ball(n, 6, (14, 14, 14)) | ball(n, 12, (40, 40, 40))
    sizes = pore_size_distribution(local_thickness(pore, periodic_xy=False, solid_below=False), h=0.5)
    assert sizes.mode == pytest.approx(12.0, rel=0.08)  # nm: 24 points x 0.5 nm
    assert sizes.volume_fraction.sum() == pytest.approx(1.0)
    assert np.sum(sizes.volume_density * np.diff(np.log10(sizes.edges))) == pytest.approx(1.0)


def test_small_pages_restores_numpy_huge_page_advice():
    """The grids are allocated without numpy's huge-page advice, and the advice is back after."""
    from taichi_dem.analysis.pages import _set_madvise_hugepage, small_pages

    before = _set_madvise_hugepage(True)
    with small_pages():
        assert _set_madvise_hugepage(False) is False  # off within
    assert _set_madvise_hugepage(before) is True  # restored on exit
