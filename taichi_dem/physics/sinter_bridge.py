"""Sinter bridges (DESIGN.md section 5): bonded beams between touching particles of the same
aggregate. So far the geometry used when bridges are created; the beam model (forces, moments,
breakage) comes with the bonded DEM.

r_sb = BRIDGE_RATIO x min(R_i, R_j), R the nominal radii.
"""

import numpy as np

BRIDGE_RATIO = 0.48


def bridge_radius(r_i, r_j):
    """Sinter-bridge radius of a pair (same unit as the radii; arrays allowed)."""
    return BRIDGE_RATIO * np.minimum(r_i, r_j)
