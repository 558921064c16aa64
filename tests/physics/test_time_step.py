"""Time-step control: the automatic step keeps the energy error of the lightest adhesive pair
below 1 % of its well depth at the largest allowed safety, with velocity Verlet's dt^2 scaling;
the safety cap holds for automatic and given steps alike; the stiffness is sampled down to
touching cores on the reduced mass."""
import math

import numpy as np
import pytest


def test_lightest_pair_energy_error_below_one_percent_at_max_safety_and_dt_squared(backend):
    from taichi_dem.config import DemSection
    from taichi_dem.verify import released_pair_energy_error

    cap = DemSection().max_safety
    # released at 0.6 nm, the worst gap of benchmarks/time_step.py at RH 0.5
    coarse = released_pair_energy_error(1.5, 0.6, cap, relative_humidity=0.5)
    fine = released_pair_energy_error(1.5, 0.6, cap / 2, relative_humidity=0.5)
    assert coarse["error"] < 0.01
    assert coarse["error"] / fine["error"] == pytest.approx(4.0, rel=0.15)
    assert coarse["dt_omega"] == pytest.approx(2 * math.pi * cap)


def test_automatic_safety_above_the_cap_is_refused(backend):
    from taichi_dem.config import ConfigError, validate_config

    with pytest.raises(ConfigError, match="dem.time_step_safety = 0.5 is above dem.max_safety"):
        validate_config({"dem": {"time_step_safety": 0.5}})
    cfg = validate_config({"dem": {"time_step_safety": 0.5, "allow_unstable_time_step": True}})
    assert cfg.dem.time_step_safety == 0.5


def test_period_from_the_stiffest_overlap_on_the_reduced_mass(backend):
    """A second evaluation: |dF/ds| by central differences of the kernel's force on a fine grid
    from touching cores to the reach, for the 1.5/1.5 pair (reduced mass m/2) and the 1.5 nm
    sphere on a wall (mass m); no tangential spring, so the normal contact sets the period."""
    from dem_helpers import normal_forces
    from taichi_dem.config import ContactSection, DemSection
    from taichi_dem.time_step import time_step_for
    from taichi_dem.model import CAPILLARY, ContactModel

    model = ContactModel.from_config(ContactSection(tangential=False, rolling=False), np.array([1.5]))
    step = time_step_for(model, np.array([1.5]), DemSection())
    mass = float(model.mass(1.5))
    gaps = np.linspace(model.delta_h - model.core_contact_overlap, model.reach, 20_001)
    w2 = []
    for other, reduced in ((1.5, mass / 2), (-1.0, mass)):
        f = normal_forces(model, 1.5, other, gaps, model.terms)[0]
        smooth = normal_forces(model, 1.5, other, gaps, model.terms & ~CAPILLARY)[0]
        bridged = np.abs(f - smooth) > 0
        inside = bridged[1:] & bridged[:-1]  # intervals inside the meniscus: not across the rupture jump
        slope = np.abs(np.diff(f) / np.diff(gaps))
        w2.append(max(slope[inside].max(), np.abs(np.diff(smooth) / np.diff(gaps)).max()) / reduced)
    assert step.contact_period == pytest.approx(2 * math.pi / math.sqrt(max(w2)), rel=0.01)
    # the deepest overlap is the stiffest: a period from the nominal overlap alone is longer
    assert step.period < 0.9 * 2 * math.pi * math.sqrt(mass / 2 / abs(np.gradient(
        normal_forces(model, 1.5, 1.5, gaps, model.terms)[0], gaps)[np.searchsorted(gaps, 0.0)]))
