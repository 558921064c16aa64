"""Pore size distribution (local thickness) against exact pore sizes and PoreSpy."""
import numpy as np
import pytest

from analysis.pores import local_thickness, pore_size_distribution


def ball(n, radius, centre=None):
    g = np.indices((n, n, n)) - (np.array(centre)[:, None, None, None] if centre is not None else n // 2)
    return (g**2).sum(0) <= radius**2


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
    assert sizes.number.sum() == pytest.approx(1.0)
    assert np.sum(sizes.volume_density * np.diff(np.log10(sizes.edges))) == pytest.approx(1.0)
