"""Bad input never gives a traceback (hypothesis): random mutations of every shipped config
(wrong types, units, signs, non-finite values, unknown keys, deleted keys, sections replaced by
values) through `validate`, and random corruptions of a small state file through `analyze` and
`export`; each ends with exit 0, or with exit 1 or 2 and a clean message: no traceback, no
pydantic internals. The states are tiny: one that a corruption left valid is analysed in
moments."""
import contextlib
import io
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from taichi_dem.cli import main
from taichi_dem.config import _emit_table, embedded_config_path
from taichi_dem.snapshot import Snapshot, save_snapshot

CONFIGS = sorted(Path(embedded_config_path()).parent.glob("*.toml"))
INTERNALS = ("Traceback", "function-after", "function-before", "pydantic", "literal[", "validation error")

SPECIAL = st.sampled_from(["5..nm", "nm", "inf nm", "-1 nm", "1e400 m", "3 MPa", "fast", "auto", "1 s", "0",
                           "1/0", "nan", "-inf Pa", "5 nm nm", "200 1/ns", "10 MPa", "tabulated", ""])
VALUES = st.one_of(st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True),
                   st.text(max_size=12), st.booleans(), st.lists(st.one_of(st.integers(), SPECIAL), max_size=3),
                   SPECIAL, st.dictionaries(st.from_regex(r"[a-z_]{1,8}", fullmatch=True), st.integers(), max_size=2))
KEYS = st.from_regex(r"[a-z_]{1,12}", fullmatch=True)


def leaves(node, path=()):
    """Key paths of a raw TOML mapping, sections included."""
    for key, value in node.items():
        yield (*path, key)
        if isinstance(value, dict):
            yield from leaves(value, (*path, key))


def mutate(raw, path, kind, value, extra_key):
    node = raw
    for key in path[:-1]:
        node = node[key]
    if kind == "set":
        node[path[-1]] = value
    elif kind == "delete":
        del node[path[-1]]
    elif kind == "unknown" and isinstance(node.get(path[-1]), dict):
        node[path[-1]][extra_key] = value
    else:
        node[extra_key] = value


def to_toml(raw) -> str:
    lines: list[str] = []
    for section, values in raw.items():
        if isinstance(values, dict):
            _emit_table(lines, section, values)
        else:  # a section replaced by a value: a top-level key
            lines.insert(0, f"{section} = {_toml(values)}")
    return "\n".join(lines) + "\n"


def _toml(value) -> str:
    from taichi_dem.config import _toml_value

    return _toml_value(value)


def cli(*argv) -> tuple[int, str]:
    """Exit code and stderr of the command line, in process; a traceback fails the test."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(list(argv))
        except SystemExit as exc:  # argparse usage errors
            code = exc.code
    return code, err.getvalue()


def assert_clean(code, err):
    assert code in (0, 1, 2), (code, err)
    assert not any(word in err for word in INTERNALS), err
    if code:
        assert err.startswith("error: ") or err.startswith("usage: "), err


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_configs_validate_cleanly(backend, tmp_path, data):
    source = data.draw(st.sampled_from(CONFIGS))
    raw = tomllib.loads(source.read_text())
    path = data.draw(st.sampled_from(list(leaves(raw))))
    kind = data.draw(st.sampled_from(["set", "delete", "unknown", "top"]))
    mutate(raw, path, kind, data.draw(VALUES), data.draw(KEYS))
    config = tmp_path / "mutated.toml"
    config.write_text(to_toml(raw))
    code, err = cli("validate", str(config))
    assert_clean(code, err)
    if code == 2 and err.count("\n") == 1:  # one problem: one line naming the file
        assert str(config) in err


def test_a_non_utf8_config_names_the_file(tmp_path):
    config = tmp_path / "latin1.toml"
    config.write_bytes("[run]\nname = \"d\xe9j\xe0\"\n".encode("latin-1"))
    code, err = cli("validate", str(config))
    assert code == 2 and str(config) in err and "not UTF-8" in err


@pytest.fixture(scope="module")
def state_bytes(tmp_path_factory) -> bytes:
    rng = np.random.default_rng(1)
    snap = Snapshot(pos=rng.uniform(0, 40e-9, (12, 3)), radius=np.full(12, 3e-9), box=[40e-9, 40e-9, 50e-9],
                    bonds=np.array([[0, 1], [2, 3]]), meta={"stage": "film"})
    path = tmp_path_factory.mktemp("state") / "state.npz"
    save_snapshot(snap, path)
    return path.read_bytes()


def corrupted_arrays(base: Path, rng: np.random.Generator, target: Path) -> None:
    """A readable archive with one entry made wrong: its values, shape, dtype, or missing."""
    with np.load(base) as data:
        arrays = {k: data[k] for k in data.files}
    key = rng.choice(sorted(arrays))
    how = rng.integers(5)
    if how == 0:
        del arrays[key]
    elif how == 1:
        arrays[key] = np.full_like(arrays[key], -1) if arrays[key].dtype.kind in "iuf" else np.array("{")
    elif how == 2:
        arrays[key] = arrays[key].reshape(-1)[:1] if arrays[key].size else np.zeros(3)
    elif how == 3:
        arrays[key] = np.full(np.shape(arrays[key]), np.nan)
    else:
        arrays[key] = np.array(["text"] * max(np.size(arrays[key]), 1))
    np.savez(target, **arrays)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["truncate", "flip", "arrays", "zero"]), seed=st.integers(0, 2**32 - 1),
       command=st.sampled_from(["analyze", "export"]))
def test_corrupted_states_are_refused_cleanly(backend, tmp_path, state_bytes, kind, seed, command):
    rng = np.random.default_rng(seed)
    path = tmp_path / "bad.npz"
    data = bytearray(state_bytes)
    if kind == "truncate":
        path.write_bytes(bytes(data[: int(rng.integers(0, len(data) - 1))]))
    elif kind == "flip":
        for at in rng.integers(0, len(data), size=int(rng.integers(1, 8))):
            data[at] ^= int(rng.integers(1, 256))
        path.write_bytes(bytes(data))
    elif kind == "arrays":
        base = tmp_path / "base.npz"
        base.write_bytes(state_bytes)
        corrupted_arrays(base, rng, path)
    else:
        path.write_bytes(b"")
    out = tmp_path / "out"
    shutil.rmtree(out, ignore_errors=True)
    argv = ["analyze", str(path), "--out", str(out), "--set", "analysis.pore_sizes=false"] if command == "analyze" \
        else ["export", str(path), "--vtk", str(out)]
    code, err = cli(*argv)
    assert_clean(code, err)
    if code:
        assert str(path) in err  # the message names the file
    else:  # the corruption left a valid state (a flip in slack bytes): the command did its job
        assert any(out.iterdir())
