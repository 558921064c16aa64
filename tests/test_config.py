from pathlib import Path

import pytest
from pydantic import ValidationError

from taichi_dem.cli import main
from taichi_dem.config import ConfigError, config_to_toml, load_config, validate_config
from taichi_dem.stages import STAGES

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

CONFIGS = sorted((Path(__file__).parent.parent / "configs").glob("*.toml"))


def test_there_are_configs():
    assert any(p.name == "quickstart.toml" for p in CONFIGS)


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_every_config_validates(path):
    cfg = load_config(path)
    assert set(cfg.run.stages) <= set(STAGES)


def test_stage_names_match_registry():
    from typing import get_args

    from taichi_dem.config import StageName
    assert set(get_args(StageName)) == set(STAGES)


def test_embedded_quickstart_is_the_configs_file():
    assert load_config(None) == load_config(Path(__file__).parent.parent / "configs" / "quickstart.toml")


def test_units_and_plain_si():
    cfg = validate_config({"neighbors": {"skin": "4 angstrom", "reach": 1.1e-9},
                           "particles": {"box": ["0.2 um", 2e-7, "100 nm"]}})
    assert cfg.neighbors.skin == pytest.approx(4e-10)
    assert cfg.neighbors.reach == pytest.approx(1.1e-9)
    assert cfg.particles.box == pytest.approx((2e-7, 2e-7, 1e-7))


def _errors(raw=None, overrides=()):
    with pytest.raises(ConfigError) as info:
        if raw is not None:
            validate_config(raw)
        else:
            load_config(None, overrides)
    return info.value.messages


def test_unknown_key_suggests():
    (msg,) = _errors({"neighbors": {"skn": "1 nm"}})
    assert msg.startswith("neighbors.skn: unknown key") and "did you mean 'skin'" in msg
    (msg,) = _errors({"particls": {}})
    assert "did you mean 'particles'" in msg


def test_wrong_unit_names_key_value_and_allowed():
    (msg,) = _errors({"neighbors": {"skin": "5 s"}})
    assert msg.startswith("neighbors.skin:") and '"5 s"' in msg and "length" in msg and "nm" in msg


def test_wrong_type_and_range():
    msgs = _errors({"particles": {"count": "many"}, "run": {"seed": -1}, "backend": {"arch": "tpu"}})
    joined = "\n".join(msgs)
    assert "particles.count:" in joined and '"many"' in joined
    assert "run.seed:" in joined and "greater than or equal to 0" in joined
    assert "backend.arch:" in joined and "'cuda'" in joined


def test_cross_field_check():
    (msg,) = _errors({"particles": {"radius_min": "20 nm"}})
    assert "radius_min" in msg and "radius_max" in msg


def test_repeated_stage_rejected():
    (msg,) = _errors({"run": {"stages": ["particles", "particles"]}})
    assert "listed twice" in msg


def test_set_overrides_any_key():
    cfg = load_config(None, ["neighbors.skin=0.3 nm", "run.seed=7", "particles.box=['1 um', '1 um', '50 nm']",
                             "backend.precision=f32"])
    assert cfg.neighbors.skin == pytest.approx(3e-10)
    assert cfg.run.seed == 7
    assert cfg.particles.box[0] == pytest.approx(1e-6)
    assert cfg.backend.precision == "f32"
    assert _errors(overrides=["neighbors.skim=1"])[0].startswith("neighbors.skim: unknown key")
    assert "expected section.key=value" in _errors(overrides=["noequals"])[0]


def test_frozen():
    cfg = load_config(None)
    with pytest.raises(ValidationError):
        cfg.run.seed = 3


def test_resolved_toml_round_trips(tmp_path):
    cfg = load_config(None, ["neighbors.skin=0.37 nm"])
    path = tmp_path / "resolved.toml"
    path.write_text(config_to_toml(cfg))
    assert load_config(path) == cfg


def test_bad_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[run\nname = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.toml")


def test_validate_command(tmp_path, capsys):
    assert main(["validate", str(CONFIGS[0])]) == 0
    assert "[run]" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text('[neighbors]\nskin = "2 kg"\n')
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "neighbors.skin" in err and '"2 kg"' in err


def test_readme_config_examples_validate():
    import re

    readme = (Path(__file__).parent.parent / "README.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", readme, flags=re.S)
    assert len(blocks) >= 2
    for block in blocks:
        raw = tomllib.loads(block)
        if "base" in raw:  # a sweep file (README, "Sweeps"): its schema, and its keys are config keys
            from taichi_dem.config import unknown_key
            from taichi_dem.sweep import SweepFile

            sweep = SweepFile.model_validate(raw)
            assert [unknown_key(k) for k in [*sweep.axes, *sweep.set]] == [None] * (len(sweep.axes) + len(sweep.set))
        else:
            validate_config(raw, "README.md")


def test_validate_prints_only_toml_on_stdout():
    """`taichi-dem validate CONFIG > resolved.toml` gives a config file: Taichi's banner and its
    "Starting on arch" line (the time-step check starts the backend) stay off stdout."""
    import subprocess
    import sys
    import tomllib

    config = Path(__file__).parent.parent / "configs" / "compaction_small.toml"
    out = subprocess.run([sys.executable, "-m", "taichi_dem", "validate", str(config)], capture_output=True,
                         text=True, check=True)
    assert validate_config(tomllib.loads(out.stdout)) == load_config(config)


@pytest.mark.parametrize("preset", ["fast", "balanced", "reference"])
def test_a_preset_fills_what_the_file_leaves_and_yields_to_it(preset, tmp_path):
    """defaults < preset < config file < --set; every shipped preset sets only config keys."""
    from taichi_dem.config import embedded_config_path

    values = tomllib.loads(embedded_config_path(f"presets/{preset}").read_text())
    cfg = validate_config({"run": {"preset": preset}})
    for section, keys in values.items():
        for key, value in keys.items():
            expected = validate_config({section: {key: value}})
            assert getattr(getattr(cfg, section), key) == getattr(getattr(expected, section), key), (section, key)
    file = validate_config({"run": {"preset": preset}, "dem": {"time_step_safety": 0.03}})
    assert file.dem.time_step_safety == 0.03
    cli = validate_config({"run": {"preset": preset}}, overrides=["dem.time_step_safety=0.04"])
    assert cli.dem.time_step_safety == 0.04
    config = tmp_path / "c.toml"
    config.write_text('[run]\nstages = ["particles", "neighbors"]\n')
    assert main(["validate", str(config), "--preset", preset]) == 0


def test_an_unknown_preset_is_refused_naming_the_key():
    with pytest.raises(ConfigError, match=r"run.preset = 'quick': allowed 'fast', 'balanced', 'reference'"):
        validate_config({"run": {"preset": "quick"}})
