"""Shared test helpers (not fixtures)."""
import numpy as np

from taichi_dem.snapshot import Snapshot


def make_snapshot(n=20, m=5, seed=0):
    rng = np.random.default_rng(seed)
    bonds = np.sort(rng.choice(n, size=(m, 2), replace=True), axis=1)
    bonds[:, 1] = np.where(bonds[:, 0] == bonds[:, 1], (bonds[:, 0] + 1) % n, bonds[:, 1])
    return Snapshot(pos=rng.uniform(0, 1e-7, (n, 3)), radius=rng.uniform(2e-9, 5e-9, n),
                    box=[1e-7, 1e-7, 1e-7], vel=rng.normal(size=(n, 3)), omega=rng.normal(size=(n, 3)) * 1e9,
                    component=rng.integers(0, 2, n), aggregate=rng.integers(-1, 4, n),
                    cluster=rng.integers(-1, 9, n), bonds=bonds,
                    bond_intact=rng.uniform(size=m) > 0.3, bond_r=rng.uniform(1e-9, 2e-9, m), plate_z=9e-8,
                    meta={"stage": "test", "step": 12})


def assert_aggregates_connected(snap: Snapshot) -> None:
    """Every aggregate of `snap` is one connected component of its bond graph."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(snap.n_bonds), (snap.bonds[:, 0], snap.bonds[:, 1])), shape=(snap.n, snap.n))
    n_comp, label = connected_components(g, directed=False)
    assert n_comp == snap.aggregate.max() + 1
    pairs = np.unique(np.stack([snap.aggregate, label], axis=1), axis=0)
    assert len(pairs) == n_comp  # one component per aggregate


def assert_plot(path, colours=(), coloured=0.0, min_size=(300, 250)) -> None:
    """A PNG plot read back: at least min_size (width, height) pixels, drawn (ink on at least 2 %
    of it, of more than two grey levels: not a blank or a bare frame) and, for each matplotlib
    colour in `colours` (the data's: "C0", "r", "#1f77b4"), at least 30 pixels of it: of that
    colour blended with the white background to more than half (thin lines are antialiased);
    with `coloured`, at least that fraction of the pixels in colour, not grey (discs, bars: the
    data of a plot whose axes alone would pass the other checks)."""
    import matplotlib.colors
    import matplotlib.image

    image = matplotlib.image.imread(path)
    height, width = image.shape[:2]
    assert width >= min_size[0] and height >= min_size[1], f"{path}: {width} x {height} pixels"
    rgb = image[..., :3]
    ink = (rgb < 0.85).any(axis=-1)
    assert ink.mean() > 0.02 and len(np.unique(np.round(rgb[ink] * 8), axis=0)) > 2, f"{path}: blank"
    assert (np.ptp(rgb, axis=-1) > 0.15).mean() >= coloured, f"{path}: too little in colour"
    for colour in colours:
        towards = np.array(matplotlib.colors.to_rgb(colour)) - 1.0  # from white to the colour
        share = (rgb - 1.0) @ towards / (towards @ towards)
        off = np.linalg.norm(rgb - 1.0 - share[..., None] * towards, axis=-1)
        near = (share > 0.5) & (off < 0.08)
        assert near.sum() >= 30, f"{path}: {near.sum()} pixels of {colour}"
