import numpy as np
import pytest

from helpers import make_snapshot

from taichi_dem.snapshot import FORMAT_VERSION, Snapshot, StateFileError, load_snapshot, save_snapshot


def test_round_trip_every_array(tmp_path):
    s = make_snapshot()
    t = load_snapshot(save_snapshot(s, tmp_path / "state.npz"))
    for key in ("pos", "radius", "vel", "omega", "component", "aggregate", "cluster", "bonds", "bond_intact",
                "bond_r", "box"):
        np.testing.assert_array_equal(getattr(t, key), getattr(s, key))
        assert getattr(t, key).dtype == getattr(s, key).dtype
    assert t.plate_z == s.plate_z and t.meta == s.meta
    assert t.component.dtype == np.int8 and t.aggregate.dtype == np.int32 and t.bonds.dtype == np.int32


def test_file_keys_are_the_design(tmp_path):
    path = save_snapshot(make_snapshot(), tmp_path / "s.npz")
    with np.load(path) as data:
        assert set(data.files) == {"pos", "radius", "vel", "omega", "component", "aggregate", "cluster", "bonds",
                                   "bond_intact", "bond_r", "bond_length0", "box", "plate_z", "meta", "format", "format_version"}
        assert int(data["format_version"]) == FORMAT_VERSION


def test_no_temporary_left(tmp_path):
    save_snapshot(make_snapshot(), tmp_path / "s.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["s.npz"]


def test_truncated_file(tmp_path):
    path = save_snapshot(make_snapshot(), tmp_path / "s.npz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(StateFileError, match="truncated"):
        load_snapshot(path)


def test_wrong_files(tmp_path):
    other = tmp_path / "other.npz"
    np.savez(other, pos=np.zeros((2, 3)))
    with pytest.raises(StateFileError, match="not a taichi-dem state"):
        load_snapshot(other)
    with pytest.raises(StateFileError, match="no such file"):
        load_snapshot(tmp_path / "missing.npz")
    text = tmp_path / "text.npz"
    text.write_text("hello")
    with pytest.raises(StateFileError, match="not a readable state file"):
        load_snapshot(text)


def test_wrong_version_and_missing_array(tmp_path):
    path = save_snapshot(make_snapshot(), tmp_path / "s.npz")
    with np.load(path) as data:
        contents = {k: data[k] for k in data.files}
    np.savez(tmp_path / "v.npz", **{**contents, "format_version": np.array(99)})
    with pytest.raises(StateFileError, match="version 99"):
        load_snapshot(tmp_path / "v.npz")
    del contents["omega"]
    np.savez(tmp_path / "m.npz", **contents)
    with pytest.raises(StateFileError, match="omega"):
        load_snapshot(tmp_path / "m.npz")


def test_reads_format_version_1(tmp_path):
    path = save_snapshot(make_snapshot(), tmp_path / "s.npz")
    with np.load(path) as data:
        contents = {k: data[k] for k in data.files if k != "cluster"}
    np.savez(tmp_path / "v1.npz", **{**contents, "format_version": np.array(1)})
    s = load_snapshot(tmp_path / "v1.npz")
    assert (s.cluster == -1).all() and s.n == 20


def test_reads_format_version_2_without_rest_lengths(tmp_path):
    path = save_snapshot(make_snapshot(), tmp_path / "s.npz")
    with np.load(path) as data:
        contents = {k: data[k] for k in data.files if k != "bond_length0"}
    np.savez(tmp_path / "v2.npz", **{**contents, "format_version": np.array(2)})
    s = load_snapshot(tmp_path / "v2.npz")
    assert s.n_bonds > 0 and np.isnan(s.bond_length0).all()


def test_inconsistent_arrays():
    with pytest.raises(StateFileError, match="rows"):
        Snapshot(pos=np.zeros((3, 3)), radius=np.ones(2), box=[1, 1, 1])
    with pytest.raises(StateFileError, match="outside"):
        Snapshot(pos=np.zeros((3, 3)), radius=np.ones(3), box=[1, 1, 1], bonds=[[0, 3]])
    with pytest.raises(StateFileError, match="positive"):
        Snapshot(pos=np.zeros((3, 3)), radius=np.array([1.0, 0.0, 1.0]), box=[1, 1, 1])


def test_subset_keeps_the_particles_and_the_bonds_between_them():
    from helpers import make_snapshot

    s = make_snapshot(n=20, m=5)
    keep = np.arange(20) % 2 == 0
    t = s.subset(keep)
    assert t.n == 10 and np.array_equal(t.pos, s.pos[keep]) and np.array_equal(t.radius, s.radius[keep])
    inside = keep[s.bonds[:, 0]] & keep[s.bonds[:, 1]]
    assert np.array_equal(t.pos[t.bonds], s.pos[s.bonds[inside]])  # the same pairs, renumbered
    assert np.array_equal(t.bond_r, s.bond_r[inside]) and np.array_equal(t.box, s.box)
