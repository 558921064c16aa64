"""Only what a scene needs is compiled: laws idle in every pair present (a zero coefficient) and
the pair table of a one-component scene are left out, with the reason, and leaving them out
changes no bit of the trajectory; `taichi-dem validate --explain` prints the model."""
import dataclasses

import numpy as np

from taichi_dem.cli import main
from taichi_dem.config import ContactSection
from taichi_dem.model import DAMPING, ELECTROSTATIC, SOLVATION, VDW, ContactModel
from tests.dem_helpers import CAPACITY

RADII = np.array([1.5, 11.5])  # the size table's extremes


def _line(model: ContactModel, name: str) -> str:
    return next(t.line() for t in model.report if t.name == name)


def test_idle_laws_are_left_out_with_the_reason(backend):
    model = ContactModel.from_config(ContactSection(damping_coefficient=0.0, solvation_force=0.0,
                                                    solvation_force_slope=0.0), RADII)
    assert not model.terms & (DAMPING | SOLVATION)
    assert _line(model, "damping") == "damping: not compiled (damping_coefficient = 0 in every pair present: no force)"
    assert "solvation_force = solvation_force_slope = 0" in _line(model, "solvation")
    assert _line(model, "van_der_waals") == "van_der_waals: not compiled (contact.van_der_waals = false)"
    # an idle law in one component only is still needed where the other one is present
    charged_a = ContactSection(electrostatic=True, B={"surface_potential": 0.0})
    assert ContactModel.from_config(charged_a, RADII).terms & ELECTROSTATIC
    assert ContactModel.from_config(charged_a, RADII, components=[0]).terms & ELECTROSTATIC
    only_b = ContactModel.from_config(charged_a, RADII, components=[1])
    assert not only_b.terms & ELECTROSTATIC
    assert "surface_potential = 0" in _line(only_b, "electrostatic")


def test_one_component_reads_its_own_parameters(backend):
    cfg = ContactSection(van_der_waals=True, B={"hamaker": 3e-19, "density": 3000.0})
    both = ContactModel.from_config(cfg, RADII)
    only_b = ContactModel.from_config(cfg, RADII, components=[1])
    assert not both.uniform and only_b.uniform
    assert only_b.pair(0, 0) == both.pair(1, 1) and only_b.density == (both.density[1],) * 2
    assert _line(only_b, "pair table") == "pair table: not compiled (only component B present)"
    assert _line(both, "pair table") == "pair table: compiled (components A and B present)"
    same = ContactModel.from_config(ContactSection(B={"hamaker": 1.5e-19}), RADII)
    assert _line(same, "pair table") == "pair table: not compiled (A and B have the same parameters)"


def _cluster(model: ContactModel, component: int, dt: float):
    """Six spheres of the size table's extremes touching in a row on the substrate, shaken:
    every contact law and the wall act."""
    from taichi_dem.dem import Simulation, dem_state
    from taichi_dem.snapshot import Snapshot

    rng = np.random.default_rng(4)
    radii = np.array([1.5, 11.5, 4.0, 2.5, 6.0, 3.0])
    x = 20.0 + np.concatenate([[0.0], np.cumsum(radii[:-1] + radii[1:])])
    pos = np.column_stack([x, np.full(6, 50.0), radii])
    snap = Snapshot(pos=pos * 1e-9, radius=radii * 1e-9, box=np.array([100.0, 100.0, 100.0]) * 1e-9,
                    vel=rng.normal(0.0, 5.0, (6, 3)), omega=rng.normal(0.0, 1e10, (6, 3)),
                    component=np.full(6, component, np.int8))
    return Simulation(dem_state(snap, model, CAPACITY), model, dt, substrate=True)


def test_leaving_idle_parts_out_changes_no_bit(backend):
    """A pruned model steps exactly as the model that compiles the idle law and reads the table."""
    cfg = ContactSection(van_der_waals=True, damping_coefficient=0.0, B={"hamaker": 3e-19, "density": 3000.0})
    pruned = ContactModel.from_config(cfg, RADII, components=[1])
    full = dataclasses.replace(ContactModel.from_config(cfg, RADII), terms=pruned.terms | DAMPING)
    assert pruned.uniform and not full.uniform and pruned.terms & VDW and not pruned.terms & DAMPING
    runs = []
    for model in (pruned, full):
        sim = _cluster(model, 1, dt=0.02)
        sim.run(300)
        runs.append((sim.state.positions(), sim.state.omega.to_numpy()[:6]))
    moved = np.abs(runs[0][0] - _cluster(pruned, 1, 0.02).state.positions()).max()
    assert moved > 1e-3  # nm: the cluster moved
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


def test_validate_explain_prints_the_model(backend, tmp_path, capsys):
    config = tmp_path / "dry.toml"
    config.write_text('[run]\nstages = ["particles", "relax"]\n[particles]\ncount = 50\n'
                      '[contact]\ncapillary = false\nrelative_humidity = 0.0\n[dem]\nmode = "single"\n')
    assert main(["validate", str(config), "--explain"]) == 0
    out = capsys.readouterr().out
    assert "capillary: not compiled (contact.capillary = false)" in out
    assert "pair table: not compiled (only component A present)" in out
    assert "sinter bridges: not compiled (dem.mode = single: every contact non-bonded)" in out
    assert "plate: not compiled (no plate in this scene)" in out
    assert "substrate: compiled (walls.substrate.model = pair, with the surface forces)" in out
    assert "time step: " in out and "0.05 x the period" in out and "of the stiffest contact" in out
