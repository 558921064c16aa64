"""Neighbour list against scipy's cKDTree: the same pair set exactly."""
import logging

import numpy as np
import pytest
from scipy.spatial import cKDTree

from taichi_dem.snapshot import Snapshot

REACH, SKIN = 1.1, 0.5
POOLED_CAPACITY = 4096


def reference_pairs(pos, radius, box, margin):
    """Pairs i < j with |d| < R_i + R_j + margin, minimum image in x, y; z open (nm)."""
    if len(pos) < 2:
        return np.zeros((0, 2), np.int64)
    cut = 2 * radius.max() + margin
    p = pos.copy()
    p[:, :2] %= box[:2]
    p[:, 2] -= p[:, 2].min()
    tree = cKDTree(p, boxsize=[box[0], box[1], p[:, 2].max() + 3 * cut])  # z box too big to wrap
    pairs = tree.query_pairs(cut, output_type="ndarray")
    d = p[pairs[:, 1]] - p[pairs[:, 0]]
    d[:, :2] -= box[:2] * np.round(d[:, :2] / box[:2])
    pairs = np.sort(pairs[np.linalg.norm(d, axis=1) < radius[pairs[:, 0]] + radius[pairs[:, 1]] + margin], axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def build(pos, radius, box, pairs_per_particle=16.0, capacity=None):
    from taichi_dem.neighbors import NeighborList
    from taichi_dem.state import ParticleState

    snap = Snapshot(pos=np.asarray(pos) * 1e-9, radius=np.asarray(radius) * 1e-9, box=np.asarray(box) * 1e-9)
    # one capacity for the small sets, so the pooled fields (and compiled kernels) are reused
    state = ParticleState.from_snapshot(snap, capacity=capacity or max(POOLED_CAPACITY, snap.n))
    nlist = NeighborList.for_state(state, REACH, SKIN, pairs_per_particle)
    nlist.build(state)
    return nlist, state


def check(pos, radius, box, **kw):
    nlist, _ = build(pos, radius, box, **kw)
    expected = reference_pairs(np.asarray(pos, float), np.asarray(radius, float), np.asarray(box, float), REACH + SKIN)
    got = nlist.pairs_numpy()
    np.testing.assert_array_equal(got, expected)
    return nlist


@pytest.mark.parametrize("seed", range(4))
def test_random_polydisperse_sets(backend, seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(200, 3000))
    box = np.array([rng.uniform(60, 150), rng.uniform(60, 150), rng.uniform(20, 100)])
    radius = np.clip(4.47 * np.exp(np.log(1.45) * rng.standard_normal(n)), 1.5, 11.5)
    pos = rng.uniform(0, 1, (n, 3)) * box
    nlist = check(pos, radius, box)
    assert nlist.n_pairs > 0


def test_pairs_across_the_periodic_boundary(backend):
    box = [60.0, 60.0, 60.0]
    pos = [[0.5, 30, 30], [59.5, 30, 30], [30, 0.2, 10], [30, 59.9, 10], [0.1, 0.1, 50], [59.9, 59.9, 50]]
    nlist = check(pos, [2.0] * 6, box)
    assert nlist.pairs_numpy().tolist() == [[0, 1], [2, 3], [4, 5]]


def test_no_pairs_along_open_z(backend):
    # z is not periodic: particles at the bottom and top of the box are not neighbours
    nlist = check([[10, 10, 0.5], [10, 10, 59.5]], [2.0, 2.0], [60.0, 60.0, 60.0])
    assert nlist.n_pairs == 0


def test_empty_cells_and_single_particle(backend):
    check([[5, 5, 5]], [3.0], [100.0, 100.0, 100.0])
    check([[5, 5, 5], [95, 95, 95]], [3.0, 3.0], [100.0, 100.0, 100.0])


def test_all_particles_in_one_cell(backend):
    rng = np.random.default_rng(5)
    pos = rng.uniform(0, 1, (200, 3)) * [3, 3, 3] + [40, 40, 40]
    nlist = check(pos, np.full(200, 2.0), [100.0, 100.0, 100.0])
    assert nlist.n_pairs == 200 * 199 // 2


def test_two_cells_per_periodic_axis(backend):
    # box between 2 and 3 cutoffs: the lateral axes have two cells, visited once each way
    rng = np.random.default_rng(7)
    radius = rng.uniform(1.0, 3.0, 300)
    cutoff = 2 * radius.max() + REACH + SKIN
    box = np.array([2.4 * cutoff, 2.9 * cutoff, 1.5 * cutoff])
    nlist = check(rng.uniform(0, 1, (300, 3)) * box, radius, box)
    assert nlist.ncell[:2].tolist() == [2, 2]


def test_particles_outside_the_box_height(backend):
    rng = np.random.default_rng(8)
    pos = rng.uniform(0, 1, (400, 3)) * [80, 80, 200] - [0, 0, 60]  # below 0 and above the 80 nm top
    pos[:20, :2] += 80.0 * rng.integers(-2, 3, (20, 2))  # unwrapped lateral coordinates
    check(pos, rng.uniform(1.5, 4.0, 400), [80.0, 80.0, 80.0])


def test_overflow_reallocates_once_with_warning(backend, caplog):
    rng = np.random.default_rng(9)
    pos = rng.uniform(0, 1, (500, 3)) * [40, 40, 40]
    with caplog.at_level(logging.WARNING, logger="taichi_dem.neighbors"):
        nlist = check(pos, np.full(500, 3.0), [40.0, 40.0, 40.0], pairs_per_particle=0.5)
    assert nlist.reallocations == 1 and nlist.overflow
    assert any("overflow" in r.message for r in caplog.records)
    assert nlist.pair_capacity >= nlist.n_pairs


def test_capacity_larger_than_live_particles(backend):
    rng = np.random.default_rng(10)
    pos = rng.uniform(0, 1, (300, 3)) * [70, 70, 40]
    check(pos, rng.uniform(1.5, 4.0, 300), [70.0, 70.0, 40.0], capacity=1000)


def test_deterministic_and_independent_of_input_order(backend):
    rng = np.random.default_rng(11)
    n = 2000
    pos = rng.uniform(0, 1, (n, 3)) * [120, 120, 60]
    radius = rng.uniform(1.5, 6.0, n)
    a = build(pos, radius, [120, 120, 60])[0].pairs_numpy()
    b = build(pos, radius, [120, 120, 60])[0].pairs_numpy()
    np.testing.assert_array_equal(a, b)
    perm = rng.permutation(n)
    c = build(pos[perm], radius[perm], [120, 120, 60])[0].pairs_numpy()
    inverse = np.empty(n, int)
    inverse[perm] = np.arange(n)
    mapped = np.sort(perm[c], axis=1)
    np.testing.assert_array_equal(mapped[np.lexsort((mapped[:, 1], mapped[:, 0]))], a)


def test_rows_are_csr(backend):
    rng = np.random.default_rng(12)
    pos = rng.uniform(0, 1, (500, 3)) * [60, 60, 60]
    nlist, _ = build(pos, rng.uniform(1.5, 4.0, 500), [60, 60, 60])
    pairs = nlist.pairs_numpy()
    starts = nlist.row_start.to_numpy()[:501]
    np.testing.assert_array_equal(np.diff(starts), np.bincount(pairs[:, 0], minlength=500))


def test_needs_rebuild_after_half_skin(backend):
    import taichi as ti

    rng = np.random.default_rng(13)
    nlist, state = build(rng.uniform(0, 1, (100, 3)) * [50, 50, 50], np.full(100, 2.0), [50, 50, 50])
    assert not nlist.needs_rebuild(state)
    pos = state.pos.to_numpy()
    pos[17, 0] += 0.45 * SKIN
    state.pos.from_numpy(pos)
    assert not nlist.needs_rebuild(state)
    pos[17, 0] += 0.1 * SKIN
    state.pos.from_numpy(pos)
    assert nlist.needs_rebuild(state)
    ti.sync()


def test_too_small_box_is_refused(backend):
    from taichi_dem.neighbors import NeighborError

    with pytest.raises(NeighborError, match="box x"):
        build([[1, 1, 1], [5, 5, 5]], [3.0, 3.0], [14.0, 40.0, 40.0])


@pytest.mark.parametrize("n", [0, 1, 5, 1023, 1024, 1025, 4097, 100_003])
def test_exclusive_scan(backend, n):
    import taichi as ti

    from taichi_dem.neighbors import SCAN_BLOCKS, exclusive_scan

    values = np.random.default_rng(n).integers(0, 50, max(n, 1)).astype(np.int32)
    src = ti.field(ti.i32, shape=max(n, 1))
    dst = ti.field(ti.i32, shape=max(n, 1) + 1)
    src.from_numpy(values)
    exclusive_scan(src, dst, n, ti.field(ti.i32, shape=SCAN_BLOCKS))
    expected = np.concatenate([[0], np.cumsum(values[:n])])
    np.testing.assert_array_equal(dst.to_numpy()[: n + 1], expected)


@pytest.mark.parametrize("height", [60.0, 24.0])  # 24 nm: two cells along z
def test_fully_periodic_box(backend, height):
    from taichi_dem.neighbors import NeighborList
    from taichi_dem.state import ParticleState

    rng = np.random.default_rng(21)
    n, box = 1500, np.array([70.0, 80.0, height])
    pos = rng.uniform(0, 1, (n, 3)) * box
    pos[:30] += box * rng.integers(-1, 2, (30, 3))  # unwrapped in all three directions
    radius = rng.uniform(1.5, 4.0, n)
    state = ParticleState.from_snapshot(Snapshot(pos=pos * 1e-9, radius=radius * 1e-9, box=box * 1e-9))
    nlist = NeighborList.for_state(state, REACH, SKIN, periodic_z=True)
    nlist.build(state)
    p = pos % box
    pairs = cKDTree(p, boxsize=box).query_pairs(2 * radius.max() + REACH + SKIN, output_type="ndarray")
    d = p[pairs[:, 1]] - p[pairs[:, 0]]
    d -= box * np.round(d / box)
    pairs = np.sort(pairs[np.linalg.norm(d, axis=1) < radius[pairs[:, 0]] + radius[pairs[:, 1]] + REACH + SKIN], axis=1)
    np.testing.assert_array_equal(nlist.pairs_numpy(), pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))])
    dz = p[pairs[:, 1], 2] - p[pairs[:, 0], 2]
    assert (np.abs(dz) > box[2] / 2).any()  # some pairs meet across the z boundary
