"""Heterogeneous coordination of two-component tunable aggregates: the analytic prediction
(derivation in docs/mixing.md).

Every PCA cluster is one component (A with probability x_A), so heterogeneous contacts are made
only where clusters meet. The hierarchical CCA joins the N_c = ceil(N_p / N_pc) clusters of an
aggregate with N_c - 1 joins, each creating one designated contact between a particle of each
side; the two particles belong to different clusters, so their components are independent and
the contact is heterogeneous with probability 2 x_A x_B. Counting each contact for both of its
particles, an ensemble has

    c_Het = 4 x_A x_B sum_a (N_c,a - 1) / sum_a N_p,a

(particle-weighted mean over aggregates). Contacts that form by chance (a pair that ends up
closer than the contact factor without being the designated pair) are neglected.
"""
from __future__ import annotations

import numpy as np


def clusters_per_aggregate(n_particles: np.ndarray, cluster_size: int) -> np.ndarray:
    """N_c = ceil(N_p / N_pc)."""
    return -(-np.asarray(n_particles, dtype=np.int64) // int(cluster_size))


def predicted_c_het(n_particles: np.ndarray, cluster_size: int, fraction_a: float) -> float:
    """Ensemble c_Het of the tunable method (contacts to the other component per particle)."""
    n = np.asarray(n_particles, dtype=np.int64)
    joins = clusters_per_aggregate(n, cluster_size) - 1
    return float(4.0 * fraction_a * (1.0 - fraction_a) * joins.sum() / n.sum())
