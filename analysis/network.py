"""Electrical resistance of the particle network (docs/resistance.md), solved with pyamg.

Nodes are the particles and two electrodes; an edge between two particles is a series of the
two particle halves (bulk, rho_k / (pi R_k) each: a cylinder of radius R and length R) and a
constriction: rho / (2 r_sb) through an intact sinter bridge (every intact bridge is an edge,
however far it is stretched), rho / (2 a) through the contact circle of a non-bonded contact (a:
the circle where the DEM spheres, nominal radius + contact_shell, intersect: the physical
contact of the DEM), or tunnelling R_0 exp(2 kappa s) across a gap s up to d_tunnel (rho: the
mean of the two resistivities). A particle touching an electrode plane connects to it through
its half. The halves in series with the constriction count part of the spreading resistance
twice (Holm's rho / (2 a) already holds the spreading into both bodies): for touching equal
spheres the edge is 18-61 % above the constriction alone, a conservative (high) estimate kept
for comparability with the published networks (docs/resistance.md). Only the part of the network connected to both electrodes enters the solve (floating
clusters would make the Laplacian singular); its reduced Laplacian is solved by smoothed
aggregation AMG with CG to a stated relative residual, or, for networks up to a million
unknowns, by sparse LU (the default "auto": film networks are chain-like, LU barely fills in and
is about 10x faster than AMG on the 600,000-particle film), and the currents into both
electrodes are checked against each other. A film that does not connect the electrodes has infinite
resistance (reported as such, never NaN).

`solve` is the plain resistor-network solver (any graph, Dirichlet node sets); `film_resistance`
builds the network of a state and its electrodes. SI units (ohm, m).
"""
from dataclasses import dataclass

import numpy as np
import pyamg
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from taichi_dem.analysis.contacts import pairs_within
from taichi_dem.measure import is_bonded, minimum_image
from taichi_dem.snapshot import Snapshot


@dataclass(frozen=True)
class NetworkSolution:
    """Conductance between the high and low node sets (S; 0 when they are not connected), the
    node potentials (V, high at 1 V, low at 0; NaN off the connected part), the currents into
    the network at the high set and out of it at the low set (A), the relative residual of the
    linear solve, and which nodes were solved (connected to both sets)."""

    conductance: float
    potential: np.ndarray
    current_in: float
    current_out: float
    residual: float
    connected: np.ndarray

    @property
    def resistance(self) -> float:
        return 1.0 / self.conductance if self.conductance > 0 else float("inf")

    @property
    def percolating(self) -> bool:
        return self.conductance > 0


def solve(n_nodes: int, edges: np.ndarray, conductance: np.ndarray, high: np.ndarray, low: np.ndarray,
          rtol: float = 1e-10, method: str = "amg") -> NetworkSolution:
    """Conductance of a resistor network between node sets `high` (1 V) and `low` (0 V).
    edges (M, 2) node pairs, conductance (M,) in S; method "amg" (pyamg smoothed aggregation +
    CG on the diagonally scaled system, to relative residual rtol), "direct" (scipy's sparse LU)
    or "auto" (direct up to DIRECT_UP_TO unknowns, amg above)."""
    edges = np.asarray(edges, np.int64).reshape(-1, 2)
    g = np.asarray(conductance, float)
    high, low = np.unique(np.asarray(high, np.int64)), np.unique(np.asarray(low, np.int64))
    potential = np.full(n_nodes, np.nan)
    empty = NetworkSolution(0.0, potential, 0.0, 0.0, 0.0, np.zeros(n_nodes, bool))
    if len(high) == 0 or len(low) == 0 or len(edges) == 0:
        return empty
    adjacency = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_nodes, n_nodes))
    _, label = connected_components(adjacency, directed=False)
    spanning = np.intersect1d(label[high], label[low])
    connected = np.isin(label, spanning)
    if not len(spanning):
        return empty
    fixed = np.zeros(n_nodes, bool)
    fixed[high] = fixed[low] = True
    value = np.zeros(n_nodes)
    value[high] = 1.0
    keep = connected[edges[:, 0]]
    e, ge = edges[keep], g[keep]
    laplacian = _laplacian(n_nodes, e, ge)
    free = np.flatnonzero(connected & ~fixed)
    v = value.copy()
    residual = 0.0
    if len(free):
        a = laplacian[free][:, free].tocsr()
        b = -laplacian[free][:, np.flatnonzero(fixed)] @ value[fixed]
        x, residual = _linear_solve(a, b, rtol, method)
        v[free] = x
    potential[connected] = v[connected]
    flow = ge * (v[e[:, 0]] - v[e[:, 1]])  # current along each edge, first node to second
    node_out = np.bincount(e[:, 0], flow, n_nodes) - np.bincount(e[:, 1], flow, n_nodes)
    current_in, current_out = float(node_out[high].sum()), float(-node_out[low].sum())
    return NetworkSolution(current_in, potential, current_in, current_out, residual, connected)


def _laplacian(n: int, edges: np.ndarray, g: np.ndarray) -> sp.csr_matrix:
    i, j = edges[:, 0], edges[:, 1]
    off = sp.coo_matrix((np.concatenate([-g, -g]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))
    diag = sp.diags(np.bincount(i, g, n) + np.bincount(j, g, n))
    return (off + diag).tocsr()


DIRECT_UP_TO = 1_000_000  # unknowns: "auto" factorises up to this size, above it pyamg


def _linear_solve(a: sp.csr_matrix, b: np.ndarray, rtol: float, method: str) -> tuple[np.ndarray, float]:
    if method == "auto":  # film networks are chain-like: sparse LU barely fills in, AMG needs ~260 CG steps
        method = "direct" if a.shape[0] <= DIRECT_UP_TO else "amg"
    if method == "direct":
        from scipy.sparse.linalg import spsolve

        x = spsolve(a.tocsc(), b)
    elif method == "amg":
        # symmetric diagonal scaling (unit diagonal), so conductances over many decades do not
        # hide in the residual; the stated residual is that of the scaled system
        scale = 1.0 / np.sqrt(a.diagonal())
        a = (sp.diags(scale) @ a @ sp.diags(scale)).tocsr()
        b = b * scale
        ml = pyamg.smoothed_aggregation_solver(a, symmetry="symmetric")
        y = ml.solve(b, tol=rtol, accel="cg", maxiter=2000)
        norm = np.linalg.norm(b)
        return y * scale, float(np.linalg.norm(b - a @ y) / norm) if norm > 0 else 0.0
    else:
        raise ValueError(f"method {method!r}: allowed are auto, amg, direct")
    norm = np.linalg.norm(b)
    return x, float(np.linalg.norm(b - a @ x) / norm) if norm > 0 else 0.0


@dataclass(frozen=True)
class Electrical:
    """Resistivities (ohm m) of components A and B, tunnelling prefactor R_0 (ohm), decay kappa
    (1/m) and range d_tunnel (m; 0: no tunnelling), the contact factor of the electrodes' contact
    rule, the DEM contact shell (m, contact.contact_shell) of the contact circles."""

    resistivity_a: float = 1.0
    resistivity_b: float = 1.0
    tunnel_r0: float = 1e4
    tunnel_kappa: float = 1e9
    tunnel_range: float = 0.0
    contact_factor: float = 1.01
    contact_shell: float = 0.075e-9


def film_edges(snap: Snapshot, el: Electrical) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Particle pairs (M, 2) sorted by (i, j), their conductances (S) and a code per edge (0 bridge,
    1 contact, 2 tunnelling), minimum image in x and y: every intact bridge, and the other pairs
    whose DEM spheres intersect or whose gap is at most the tunnelling range."""
    rho = np.where(snap.component == 0, el.resistivity_a, el.resistivity_b)
    half = rho / (np.pi * snap.radius)  # bulk of one particle half, ohm
    bonds = np.sort(snap.bonds[snap.bond_intact], axis=1).astype(np.int64)
    pairs = pairs_within(snap, 1.0, max(2.0 * el.contact_shell, el.tunnel_range))
    pairs = pairs[~is_bonded(pairs, snap)]
    i, j = pairs[:, 0], pairs[:, 1]
    d = minimum_image(snap.pos[j] - snap.pos[i], snap.box)
    r = np.linalg.norm(d, axis=1)
    d_i, d_j = snap.radius[i] + el.contact_shell, snap.radius[j] + el.contact_shell
    x = (r**2 + d_i**2 - d_j**2) / (2 * r)
    circle = np.sqrt(np.maximum(d_i**2 - x**2, 0.0))
    contact = r < d_i + d_j
    gap = r - snap.radius[i] - snap.radius[j]
    keep = contact | (gap <= el.tunnel_range)
    rho_ij = 0.5 * (rho[i] + rho[j])
    constriction = np.where(contact, rho_ij / (2 * np.maximum(circle, 1e-300)),
                            el.tunnel_r0 * np.exp(2 * el.tunnel_kappa * np.maximum(gap, 0.0)))[keep]
    bond_constriction = 0.5 * (rho[bonds[:, 0]] + rho[bonds[:, 1]]) / (2 * snap.bond_r[snap.bond_intact])
    edges = np.concatenate([bonds, pairs[keep]])
    code = np.concatenate([np.zeros(len(bonds), np.int64), np.where(contact, 1, 2)[keep]])
    resistance = np.concatenate([bond_constriction, constriction]) + half[edges[:, 0]] + half[edges[:, 1]]
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    return edges[order], 1.0 / resistance[order], code[order]


def film_resistance(snap: Snapshot, el: Electrical, direction: str = "in_plane", rtol: float = 1e-10,
                    height_quantile: float = 0.99, sensor_length: float = 1e-3, sensor_gap: float = 1e-4,
                    method: str = "auto") -> dict:
    """Resistance of a film between two electrodes: "in_plane" (planes x = 0 and x = L_x, the
    film cut open there and periodic in y; also the sheet resistance R L_y / L_x and the
    resistance of a sensor of electrode length `sensor_length` and gap `sensor_gap`, m) or
    "through_plane" (the substrate and the plate, or, without a plate or when no particle
    touches it, the plane at the film height, the `height_quantile` of the particle tops). The dict holds the particle potentials
    (V, the high electrode at 1 V) as the array `potential_V`."""
    pairs, g, code = film_edges(snap, el)
    n = snap.n
    rho = np.where(snap.component == 0, el.resistivity_a, el.resistivity_b)
    half = rho / (np.pi * snap.radius)
    if direction == "in_plane":
        length = snap.box[0]
        x = snap.pos[:, 0] % length
        raw = x[pairs[:, 1]] - x[pairs[:, 0]]
        inside = np.abs(raw) < 0.5 * length  # edges across x = 0 = L_x are cut by the electrodes
        pairs, g, code = pairs[inside], g[inside], code[inside]
        reach = el.contact_factor * snap.radius  # touching a plane by the contact rule
        at_low, at_high = x < reach, x > length - reach
    elif direction == "through_plane":
        tol = (el.contact_factor - 1.0) * snap.radius
        tops = snap.pos[:, 2] + snap.radius
        pressed = np.isfinite(snap.plate_z) and bool((tops >= snap.plate_z - tol).any())
        top = snap.plate_z if pressed else float(np.quantile(tops, height_quantile))
        at_low, at_high = snap.pos[:, 2] - snap.radius <= tol, snap.pos[:, 2] + snap.radius >= top - tol
    else:
        raise ValueError(f"direction {direction!r}: allowed are in_plane, through_plane")
    low_node, high_node = n, n + 1
    edges = np.concatenate([pairs, np.column_stack([np.flatnonzero(at_low), np.full(at_low.sum(), low_node)]),
                            np.column_stack([np.flatnonzero(at_high), np.full(at_high.sum(), high_node)])])
    cond = np.concatenate([g, 1.0 / half[at_low], 1.0 / half[at_high]])
    sol = solve(n + 2, edges, cond, [high_node], [low_node], rtol, method)
    flow = np.abs(cond * np.nan_to_num(sol.potential[edges[:, 0]] - sol.potential[edges[:, 1]]))
    through = 0.5 * (np.bincount(edges[:, 0], flow, n + 2) + np.bincount(edges[:, 1], flow, n + 2))[:n]
    out = {"direction": direction, "percolating": sol.percolating, "resistance_ohm": sol.resistance,
           "conductance_S": sol.conductance, "current_in_A": sol.current_in, "current_out_A": sol.current_out,
           "current_balance": abs(sol.current_in - sol.current_out) / sol.current_in if sol.percolating else 0.0,
           "relative_residual": sol.residual, "rtol": rtol, "solver": method,
           "fraction_connected": float(sol.connected[:n].mean()),
           "fraction_carrying_current": float((through > 1e-6 * sol.current_in).mean()) if sol.percolating else 0.0,
           "edges": {"bridges": int((code == 0).sum()), "contacts": int((code == 1).sum()),
                     "tunnelling": int((code == 2).sum())},
           "potential_V": sol.potential[:n]}  # per particle (NaN off the connected part): not for JSON
    if direction == "in_plane":
        sheet = sol.resistance * snap.box[1] / snap.box[0]
        out.update({"sheet_resistance_ohm": sheet, "sensor_length_m": sensor_length, "sensor_gap_m": sensor_gap,
                    "sensor_resistance_ohm": sheet * sensor_gap / sensor_length})
    return out
