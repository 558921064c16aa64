"""The Python API of README "Python": the quick start through `taichi_dem` alone, with the small
overrides of the slow CLI quick-start test and without the compaction (kept for the slow test)."""
import json

import pytest

from tolerance import PRECISION

SMALL = ["aggregates.count=10", 'film.width=["250 nm", "250 nm"]', f'backend.precision="{PRECISION}"',
         'run.stages=["aggregates", "film", "analysis"]']


def test_quick_start_through_the_api(backend, tmp_path):
    import taichi_dem as td

    cfg = td.load_config(None, SMALL)
    assert isinstance(cfg, td.Config) and cfg.run.name == "quickstart"
    folder = td.run(cfg, out=tmp_path / "run")
    assert folder == tmp_path / "run"
    results = json.loads((folder / "results.json").read_text())
    snap = td.load_state(folder)
    assert isinstance(snap, td.Snapshot) and snap.n == results["film"]["particles"]
    again = td.analysis.analyze(snap, tmp_path / "again", td.analysis.settings(cfg.analysis, cfg.contact.contact_shell))
    assert again["porosity"]["porosity"] == results["analysis"]["porosity"]["porosity"]
    assert again["coordination"]["mean"] == results["analysis"]["coordination"]["mean"]


def test_api_errors_name_the_key(tmp_path):
    import taichi_dem as td

    with pytest.raises(td.ConfigError, match="aggregates.count"):
        td.load_config(None, ["aggregates.count=-3"])
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        td.nope  # noqa: B018
