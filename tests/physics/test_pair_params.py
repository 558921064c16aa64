"""Per-component-pair contact parameters (docs/models/pair_parameters.md): a B-B pair with a doubled Hamaker
constant feels twice the van der Waals force of A-A, and the mixed A-B pair follows the stated
rule (geometric mean), in the pair kernel itself; the other rules and the explicit [contact.AB];
per-component densities in the masses and the time step; the screened-Coulomb law added as a unit
against its closed form; and the errors of what cannot be mixed. Kernel units (nm, ps, ag)."""
import math

import numpy as np
import pytest

from dem_helpers import ELASTIC, make_sim, normal_forces
from taichi_dem.config import ConfigError, ContactSection, DemSection, validate_config
from taichi_dem.physics import registry
from tolerance import per_precision

VDW_ONLY = dict(ELASTIC, van_der_waals=True)
A_VDW = 1.5e-19  # J
# a law against its closed form: f32 measured 3.4e-8 (the exponential)
CLOSED_FORM_RTOL = per_precision(f64=1e-12, mixed=1e-12, f32=1e-6)


def _two_spheres(components, gap_nm=1.0, **contact):
    """A resting 2.5/2.5 nm pair at nominal gap gap_nm, of the given components, forces evaluated."""
    sim, _ = make_sim([[0.0, 0.0, 0.0], [5.0 + gap_nm, 0.0, 0.0]], [2.5, 2.5], **contact)
    comp = np.zeros(sim.state.capacity, np.int32)
    comp[:2] = components
    sim.state.component.from_numpy(comp)
    sim.rebuild()
    sim.evaluate_forces()
    return float(sim.force.to_numpy()[1, 0])


def test_doubled_hamaker_of_b_doubles_the_b_b_force_and_mixes_geometrically(backend):
    """F_vdW = -A R* / (6 D^2) at core gap D = 1 + 0.57 nm, R* = 2.575/2 nm: A-A with A, B-B with
    2A, A-B with sqrt(2) A (the geometric rule), read from the pair kernel's force on particle 1."""
    contact = dict(VDW_ONLY, B={"hamaker": 2 * A_VDW})
    aa, bb, ab = (_two_spheres(c, **contact) for c in ([0, 0], [1, 1], [0, 1]))
    r_star, core_gap = 2.575 / 2, 1.0 + 2 * 0.285
    expected = -A_VDW * 1e15 * r_star / (6 * core_gap**2)  # J -> ag nm^2/ps^2
    assert aa == pytest.approx(expected, rel=1e-12)
    assert bb == pytest.approx(2 * aa, rel=1e-12)
    assert ab == pytest.approx(math.sqrt(2) * aa, rel=1e-12)
    assert _two_spheres([1, 0], **contact) == pytest.approx(ab, rel=1e-14)  # the table is symmetric


def test_a_model_with_equal_components_is_uniform_and_unchanged(backend):
    """[contact.B] equal to [contact] keeps the model uniform (the kernels read no components); a
    non-uniform model gives component-0 particles exactly the uniform model's forces."""
    from taichi_dem.model import ContactModel

    assert ContactModel.from_config(ContactSection(B={"hamaker": A_VDW}), np.array([2.5])).uniform
    assert not ContactModel.from_config(ContactSection(B={"hamaker": 2 * A_VDW}), np.array([2.5])).uniform
    for gap in (1.0, 0.05, -0.1):
        full = dict(van_der_waals=True)
        assert _two_spheres([0, 0], gap, **full, B={"hamaker": 3 * A_VDW}) == _two_spheres([0, 0], gap, **full)


def test_mixing_rules_and_the_explicit_pair():
    """Arithmetic lengths, geometric energies and forces, harmonic strengths, [contact.AB] wins."""
    cfg = ContactSection(A={"slip_length": "0.4 nm", "shear_strength": "1 GPa", "solvation_force": "-4 nN"},
                         B={"slip_length": "0.6 nm", "shear_strength": "0.25 GPa", "solvation_force": "-9 nN"},
                         AB={"rolling_strength": "0.1 GPa"})
    v = registry.pair_values(cfg)
    assert v[0][1]["slip_length"] == pytest.approx(0.5e-9, rel=1e-14)
    assert v[0][1]["shear_strength"] == pytest.approx(2 * 1e9 * 0.25e9 / 1.25e9, rel=1e-14)
    assert v[0][1]["solvation_force"] == pytest.approx(-6e-9, rel=1e-14)
    assert v[0][1]["rolling_strength"] == 0.1e9 and v[1][0]["rolling_strength"] == 0.1e9
    assert v[0][0]["rolling_strength"] == v[1][1]["rolling_strength"] == 0.25e9
    assert v[0][0]["slip_length"] == 0.4e-9 and v[1][1]["slip_length"] == 0.6e-9  # own values, not mixed
    assert v[0][1]["water_shell"] == ContactSection().water_shell  # run keys as given


@pytest.mark.parametrize("table, expected", [
    ({"A": {"water_shell": "0.3 nm"}}, "contact.A.water_shell: one value for the run"),
    ({"AB": {"density": 5000}}, "contact.AB.density: a property of each component"),
    ({"A": {"solvation_force": "1 nN"}}, "give the pair's value explicitly in [contact.AB]"),
    ({"C": {"hamaker": 1e-19}}, "contact.C"),
])
def test_what_cannot_be_given_per_component_is_a_clear_error(table, expected):
    with pytest.raises(ConfigError) as info:
        validate_config({"contact": table})
    assert expected in str(info.value)


def test_density_per_component_sets_the_masses_and_the_time_step(backend):
    """A component of 1/8 the density has 1/8 the mass; a film of it only has the time step of
    the dense one times sqrt(1/8) (every oscillator's mass scales, the springs do not)."""
    from taichi_dem.time_step import time_step_for
    from taichi_dem.model import ContactModel

    model = ContactModel.from_config(ContactSection(B={"density": 4230.0 / 8}), np.array([1.5, 4.0]))
    radii = np.array([1.5, 2.0, 4.0])
    assert model.mass(radii, 1) == pytest.approx(model.mass(radii, 0) / 8, rel=1e-14)
    dense = time_step_for(model, radii, DemSection(), components=np.zeros(3, int))
    light = time_step_for(model, radii, DemSection(), components=np.ones(3, int))
    both = time_step_for(model, radii, DemSection())
    assert light.dt == pytest.approx(dense.dt / math.sqrt(8), rel=1e-9)
    assert both.dt == pytest.approx(light.dt, rel=1e-9)  # unknown components: the worst pair


def _coulomb(psi_i, psi_j, core_gap_nm, r_core_i, r_core_j, debye_nm=1.0, eps_r=78.5):
    """F (kernel units) = 4 pi eps_r eps_0 kappa psi_i psi_j R_eff exp(-kappa D), evaluated in SI here."""
    r_eff = r_core_i * r_core_j / (r_core_i + r_core_j) * 1e-9
    kappa = 1 / (debye_nm * 1e-9)
    f_si = 4 * math.pi * eps_r * 8.8541878128e-12 * kappa * psi_i * psi_j * r_eff * math.exp(-kappa * core_gap_nm * 1e-9)
    return f_si * 1e6  # N -> ag nm/ps^2


def test_screened_coulomb_against_its_closed_form(backend):
    """Like potentials repel, opposite ones attract, with the Debye-Hueckel magnitude at every gap
    up to the cutoff and nothing beyond; small with large particle; a wall takes the particle's
    potential (sphere-plane: R_eff the core radius)."""
    from taichi_dem.model import ELECTROSTATIC, ContactModel

    cfg = ContactSection(**ELASTIC, electrostatic=True, A={"surface_potential": "-30 mV"},
                         B={"surface_potential": "+20 mV"})
    model = ContactModel.from_config(cfg, np.array([1.5, 10.0]))
    gaps = np.array([0.2, 0.5, 1.0, 2.0, 4.0, 4.5, 6.0])  # nominal gaps (no overlap: Hertz is 0)
    core = gaps + 2 * 0.285
    for (c, d, psi_c, psi_d) in ((0, 0, -0.03, -0.03), (0, 1, -0.03, 0.02), (1, 1, 0.02, 0.02)):
        for r_i, r_j in ((1.5, 1.5), (1.5, 10.0)):
            got = normal_forces(model, r_i, r_j, gaps, ELECTROSTATIC, c, d)[0]
            want = [_coulomb(psi_c, psi_d, g, r_i - 0.285, r_j - 0.285) if g < 5.0 else 0.0 for g in core]
            np.testing.assert_allclose(got, want, rtol=CLOSED_FORM_RTOL, atol=0)
    assert normal_forces(model, 1.5, 1.5, [0.5], ELECTROSTATIC, 0, 1)[0, 0] < 0  # opposite: attraction
    wall = normal_forces(model, 10.0, -1.0, gaps, ELECTROSTATIC, 1, 1)[0]
    r_core = 10.0 - 0.285
    want = [4 * math.pi * 78.5 * 8.8541878128e-12 * 1e9 * 0.02**2 * r_core * 1e-9 * math.exp(-g) * 1e6
            if g < 5.0 else 0.0 for g in core]
    np.testing.assert_allclose(wall, want, rtol=CLOSED_FORM_RTOL)
    assert model.reach >= 5.0 - 2 * 0.285  # the neighbour list reaches the cutoff


def test_screened_coulomb_repulsion_separates_a_pair_in_a_run(backend):
    """Two like-charged touching spheres pushed apart by the double layer gain the kinetic energy
    the potential loses: W(D) = 4 pi eps_r eps_0 psi^2 R_eff exp(-kappa D), energy conserved
    to 1e-3 over the flight (velocity Verlet at the auto time step, no damping)."""
    contact = dict(ELASTIC, electrostatic=True, surface_potential="-50 mV")
    sim, _ = make_sim([[0.0, 0.0, 0.0], [5.0 + 0.3, 0.0, 0.0]], [2.5, 2.5], **contact)
    r_eff = (2.5 - 0.285) / 2 * 1e-9

    def energy(gap_nm):
        d = (gap_nm + 0.57) * 1e-9
        return 4 * math.pi * 78.5 * 8.8541878128e-12 * 0.05**2 * r_eff * math.exp(-d / 1e-9) * 1e15  # J -> kernel

    e0 = energy(0.3)
    sim.run(4000)
    pos = sim.state.positions()
    gap = float(pos[1, 0] - pos[0, 0]) - 5.0
    assert gap > 1.0  # it flew apart
    assert sim.kinetic_energy() + energy(min(gap, 5.0 - 0.57)) == pytest.approx(e0, rel=1e-3)


def test_component_tables_print_with_units_and_round_trip():
    """`taichi-dem validate` prints [contact.B] and [contact.AB] with their units, and the printed
    config reads back to the same config."""
    import tomllib

    from taichi_dem.config import config_to_toml

    cfg = validate_config({"contact": {"B": {"hamaker": "3e-19 J", "density": 6950},
                                       "AB": {"shear_strength": "0.4 GPa"}}})
    text = config_to_toml(cfg)
    assert '[contact.B]\ndensity = "6950 kg/m^3"\nhamaker = "3e-19 J"' in text
    assert '[contact.AB]\nshear_strength = "400 MPa"' in text
    assert validate_config(tomllib.loads(text)) == cfg
