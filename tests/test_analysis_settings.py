"""The analysis takes plain settings: `settings` carries every [analysis] key into its SI
dataclasses, replaces what it is asked to, and the analysis module never reads a config section."""
import dataclasses
import pathlib

from taichi_dem.analysis.settings import Settings, settings
from taichi_dem.config import validate_config


def test_settings_carry_every_key_of_the_section():
    cfg = validate_config({"analysis": {"grid_spacing": "0.7 nm", "top_skin": "2 nm", "height_quantile": 0.95,
                                        "contact_factor": 1.02, "pore_sizes": False, "pore_size_bins": 12,
                                        "vtk": False, "max_chunk_points": 5000, "max_pore_grid_points": 6000,
                                        "max_image_points": 7000, "max_grid_points": 8000,
                                        "resistance": {"resistivity_a": 2.0, "resistivity_b": 3.0,
                                                       "tunnel_resistance": 5e3, "tunnel_decay_length": "0.5 nm",
                                                       "tunnel_range": "1 nm", "rtol": 1e-8, "solver": "amg",
                                                       "directions": ["in_plane"], "sensor_length": "2 mm",
                                                       "sensor_gap": "0.2 mm"}}})
    s = settings(cfg.analysis, 0.1e-9)
    assert (s.grid_spacing, s.top_skin, s.height_quantile, s.contact_factor) == (0.7e-9, 2e-9, 0.95, 1.02)
    assert (s.pore_sizes, s.pore_size_bins, s.vtk) == (False, 12, False)
    assert dataclasses.astuple(s.limits) == (5000, 6000, 7000, 8000)
    r = s.resistance
    assert (r.directions, r.rtol, r.solver, r.sensor_length, r.sensor_gap) == (("in_plane",), 1e-8, "amg", 2e-3, 2e-4)
    e = r.electrical
    assert (e.resistivity_a, e.resistivity_b, e.tunnel_r0, e.tunnel_range) == (2.0, 3.0, 5e3, 1e-9)
    assert e.tunnel_kappa == 1.0 / 0.5e-9 and e.contact_factor == 1.02 and e.contact_shell == 0.1e-9
    # the section's fields all reach the settings: one field per key, no key dropped
    keys = set(type(cfg.analysis).model_fields) - {"resistance"}
    named = {f.name for f in dataclasses.fields(Settings)} | {f"{f.name}_points" for f in
                                                            dataclasses.fields(type(s.limits))}
    assert keys <= named


def test_settings_from_the_defaults_with_changes():
    s = settings(grid_spacing=0.5e-9, resistance=None, contact_factor=1.05)
    d = settings()
    assert s.grid_spacing == 0.5e-9 and s.resistance is None and d.resistance is not None
    assert d.grid_spacing == validate_config({}).analysis.grid_spacing
    assert settings(contact_factor=1.05).resistance.electrical.contact_factor == 1.05  # one contact rule


def test_report_reads_no_config_section():
    source = (pathlib.Path(__file__).parents[1] / "analysis" / "report.py").read_text()
    assert "taichi_dem.config" not in source and "AnalysisSection" not in source
