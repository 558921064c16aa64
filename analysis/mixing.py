"""Heterogeneous coordination of two-component tunable aggregates: the analytic prediction
(derivation in docs/mixing.md), its 2D side (what projections of the aggregates show:
`project_aggregates`, `project_state`) and the 2D-to-3D estimator (`calibrate`, `estimate`).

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

from pathlib import Path

import numpy as np

from taichi_dem.snapshot import Snapshot

# the 2D parameters of one projection (`projection.measure_2d`) and what the rows add
MEASURES_2D = ("particles", "contacts", "heterogeneous_contacts", "coordination", "c_het", "c_het_normalised",
               "clusters", "cluster_size")


def clusters_per_aggregate(n_particles: np.ndarray, cluster_size: int) -> np.ndarray:
    """N_c = ceil(N_p / N_pc)."""
    return -(-np.asarray(n_particles, dtype=np.int64) // int(cluster_size))


def predicted_c_het(n_particles: np.ndarray, cluster_size: int, fraction_a: float) -> float:
    """Ensemble c_Het of the tunable method (contacts to the other component per particle)."""
    n = np.asarray(n_particles, dtype=np.int64)
    joins = clusters_per_aggregate(n, cluster_size) - 1
    return float(4.0 * fraction_a * (1.0 - fraction_a) * joins.sum() / n.sum())


def aggregate_c_het(snap: Snapshot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per aggregate of `snap` (ids >= 0): its id, particle count and 3D heterogeneous
    coordination 2 H / N_p from its bonds (H: bonds joining A and B)."""
    ids, counts = np.unique(snap.aggregate[snap.aggregate >= 0], return_counts=True)
    i, j = snap.bonds[:, 0], snap.bonds[:, 1]
    het = snap.component[i] != snap.component[j]
    heterogeneous = np.bincount(np.searchsorted(ids, snap.aggregate[i[het]]), minlength=len(ids))
    return ids, counts, 2.0 * heterogeneous / counts


def random_directions(count: int, seed: int) -> np.ndarray:
    """(count, 3) unit vectors uniform on the sphere (normalised Gaussian triples)."""
    v = np.random.default_rng([int(seed), 7]).normal(size=(count, 3))
    return v / np.linalg.norm(v, axis=1)[:, None]


def _project(pos, radius, component, direction, pixel, psi, contact_factor, period=(0.0, 0.0)):
    """The projection, its accessible particles and their 2D parameters (`projection.measure_2d`)."""
    from taichi_dem.analysis.projection import accessible, measure_2d, project

    proj = project(pos, radius, direction, pixel=pixel, period=period)
    keep = accessible(proj, psi)
    measured = measure_2d(proj.centres[keep], radius[keep], component[keep], period, contact_factor)
    seen = proj.visible > 0
    counts = {"visible": int(seen.sum()), "invisible": int((~seen).sum()), "inaccessible": int((seen & ~keep).sum())}
    return proj, keep, {**counts, **measured}


def project_aggregates(snap: Snapshot, folder: str | Path, *, orientations: int, pixel: float, psi: float,
                       contact_factor: float, attenuation_length: float, images: int, seed: int
                       ) -> tuple[dict[str, np.ndarray], dict]:
    """Each aggregate of `snap` seen alone along `orientations` random directions
    (`random_directions`): per (aggregate, orientation) a row of the 3D truth (particles,
    c_het_3d) and the 2D parameters of its accessible particles (MEASURES_2D, with the visible,
    invisible and inaccessible counts); the first `images` projections' pictures into
    `folder` (`projection.write_images`). Returns the columns and a summary (means over rows)."""
    from taichi_dem.analysis.projection import particle_colours, write_images

    ids, counts, c_het_3d = aggregate_c_het(snap)
    directions = random_directions(orientations, seed)
    order = np.argsort(snap.aggregate, kind="stable")
    members = np.split(order[np.count_nonzero(snap.aggregate < 0):], np.cumsum(counts)[:-1])
    rows: dict[str, list] = {}
    colours = particle_colours(np.array([0, 1]), np.zeros(2, int))  # by component
    for a, index in enumerate(members):
        for k, direction in enumerate(directions):
            proj, _, measured = _project(snap.pos[index], snap.radius[index], snap.component[index], direction, pixel,
                                         psi, contact_factor)
            row = {"aggregate": int(ids[a]), "orientation": k, "dx": direction[0], "dy": direction[1],
                   "dz": direction[2], "particles_3d": int(counts[a]), "c_het_3d": float(c_het_3d[a]), **measured}
            for key, value in row.items():
                rows.setdefault(key, []).append(value)
            if a * orientations + k < images:
                write_images(folder, f"aggregate_{ids[a]}_{k}", proj, colours[snap.component[index]],
                             attenuation_length)
    columns = {k: np.asarray(v) for k, v in rows.items()}
    summary = {"projections": len(columns["aggregate"]), "aggregates": len(ids), "orientations": orientations,
               "pixel_m": pixel, "psi": psi, "contact_factor": contact_factor,
               "mean": {k: float(np.nanmean(columns[k])) for k in ("c_het_3d", *MEASURES_2D, "visible", "invisible",
                                                                   "inaccessible")}}
    return columns, summary


def project_state(snap: Snapshot, folder: str | Path, *, direction, pixel: float, psi: float, contact_factor: float,
                  attenuation_length: float, stem: str = "state") -> dict:
    """The whole state along `direction` (a film seen along z wraps with its periodic cell):
    its pictures (`projection.write_images`), `<stem>_particles.csv` (per particle u, v,
    radius, component, visible fraction, accessible) in `folder`, and the 2D parameters."""
    from taichi_dem.analysis.projection import particle_colours, view_axes, write_images
    from taichi_dem.files import write_csv

    u, v, _ = view_axes(direction)
    axes = [int(np.argmax(np.abs(a))) for a in (u, v)]
    aligned = all(abs(np.abs(a).max() - 1.0) < 1e-12 for a in (u, v))
    period = tuple(float(snap.box[k]) if aligned and k < 2 else 0.0 for k in axes)  # x and y wrap
    proj, keep, measured = _project(snap.pos, snap.radius, snap.component, direction, pixel, psi, contact_factor,
                                    period)
    files = write_images(folder, stem, proj, particle_colours(snap.component, snap.aggregate), attenuation_length)
    files.append(write_csv(Path(folder) / f"{stem}_particles.csv", {
        "u_m": proj.centres[:, 0], "v_m": proj.centres[:, 1], "radius_m": snap.radius, "component": snap.component,
        "visible_fraction": proj.visible_fraction, "accessible": keep}))
    return {"direction": list(map(float, direction)), "pixel_m": proj.pixel, "period_m": list(period), "psi": psi,
            "contact_factor": contact_factor, **measured, "files": [str(f) for f in files]}


# --- the 2D-to-3D estimator ---------------------------------------------------------------
LEVEL = 0.95  # the estimator's intervals: 95 % (its stated uncertainty)


def polynomial_fit(x: np.ndarray, y: np.ndarray, degree: int) -> dict:
    """Least squares y = sum_k c_k x^k (k = 0..degree) with the constants' 95 % confidence
    intervals, and the spread of single cases as a line in x, s(x) = s0 + s1 x (fitted to
    sqrt(pi/2) |residual|): the scatter of c_Het is not the same at every mixing, and the
    prediction intervals follow it."""
    from scipy import stats

    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    design = np.vander(x, degree + 1, increasing=True)
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    residual = y - design @ coef
    dof = max(len(x) - degree - 1, 1)
    covariance = float(residual @ residual) / dof * np.linalg.inv(design.T @ design)
    t = stats.t.ppf(0.5 + LEVEL / 2, dof)
    half = t * np.sqrt(np.diag(covariance))
    spread, *_ = np.linalg.lstsq(design[:, :2], np.sqrt(np.pi / 2) * np.abs(residual), rcond=None)
    return {"coefficients": coef.tolist(), "coefficients_ci": np.column_stack([coef - half, coef + half]).tolist(),
            "covariance": covariance.tolist(), "residual_rms": float(np.sqrt(np.mean(residual**2))),
            "spread": [float(spread[0]), float(spread[1])], "points": int(len(x)), "dof": dof,
            "x_range": [float(x.min()), float(x.max())]}


def _predict(fit: dict, x: float) -> tuple[float, float, float, float]:
    """(value, standard uncertainty, interval low, high) of the fit at x: the spread of single
    cases there and the uncertainty of the curve, combined; the interval at LEVEL."""
    from scipy import stats

    powers = x ** np.arange(len(fit["coefficients"]))
    value = float(powers @ np.asarray(fit["coefficients"]))
    spread = max(fit["spread"][0] + fit["spread"][1] * x, 0.1 * fit["residual_rms"])
    sigma = float(np.sqrt(spread**2 + powers @ np.asarray(fit["covariance"]) @ powers))
    t = stats.t.ppf(0.5 + LEVEL / 2, fit["dof"])
    return value, sigma, value - t * sigma, value + t * sigma


def fit_calibration(table: dict[str, np.ndarray]) -> dict:
    """The 2D-to-3D correlation from projections (columns of projections.csv over a study):
    c_Het,3D = c0 + c1 x + c2 x^2 with x = c_Het,2D / c_2D (per projection: the aggregate's 3D
    truth against its image; a line misses both ends: measured 0.84 for a true 1.0 at particle-
    level mixing), and ln N_pc = c0 + c1 ln(2D cluster size) over the two-component points (N_pc
    >= 1), each with its constants' confidence intervals and the residual spread."""
    x = np.asarray(table["c_het_normalised"], dtype=np.float64)
    y = np.asarray(table["c_het_3d"], dtype=np.float64)
    size = np.asarray(table["cluster_size"], dtype=np.float64)
    n_pc = np.asarray(table["n_pc"], dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    sized = np.isfinite(size) & (size > 0) & (n_pc >= 1)
    return {"c_het_3d": {"from": "c_het_normalised", **polynomial_fit(x[ok], y[ok], 2)},
            "log_n_pc": {"from": "log_cluster_size",
                         **polynomial_fit(np.log(size[sized]), np.log(n_pc[sized]), 1)},
            "n_pc_values": sorted({int(v) for v in n_pc[sized]}), "level": LEVEL}


def study_table(study: str | Path, seeds=None) -> dict[str, np.ndarray]:
    """projections.csv of every finished point of the sweep in `study` (of the given seeds), one
    table with each row's point seed."""
    import csv
    import json

    study = Path(study)
    record = json.loads((study / "sweep.json").read_text())
    rows = []
    for point in record["points"]:
        path = study / "points" / point["key"] / "projections.csv"
        if path.is_file() and (seeds is None or point["seed"] in seeds):
            with open(path) as f:
                rows += [{**r, "seed": point["seed"]} for r in csv.DictReader(f)]
    if not rows:
        raise ValueError(f"{study}: no finished point with projections.csv"
                         + (f" for seeds {list(seeds)}" if seeds is not None else "")
                         + " (run the study's sweep first: configs/studies/mixing.toml)")
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def calibrate(study: str | Path, seeds=None) -> dict:
    """Fit the estimator on the study in `study` (`fit_calibration` of `study_table`), write
    mixing_calibration.json and the two figures there (plots/c_het_3d_vs_n_pc.png with the
    analytic prediction, plots/c_het_2d_vs_3d.png with the fit); returns the calibration."""
    from taichi_dem.analysis.plots import c_het_figures
    from taichi_dem.files import write_json

    study = Path(study)
    table = study_table(study, seeds)
    calibration = {**fit_calibration(table), "study": str(study.resolve()),
                   "seeds": sorted({int(s) for s in table["seed"]}), "projections": int(len(table["seed"]))}
    write_json(study / "mixing_calibration.json", calibration)
    n_pc = np.asarray(table["n_pc"])
    values = sorted(set(n_pc.tolist()))
    per = [table["c_het_3d"][n_pc == v] for v in values]
    # the prediction from the aggregates' own sizes: one row per aggregate and orientation, so per aggregate
    sizes = [table["particles_3d"][(n_pc == v) & (table["orientation"] == 0)] for v in values]
    fraction_a = [float(np.mean(table["fraction_a"][n_pc == v])) if "fraction_a" in table else 0.5 for v in values]
    predicted = [predicted_c_het(s.astype(int), int(v), x) for s, v, x in zip(sizes, values, fraction_a)]
    c_het_figures(study / "plots", np.array(values), [float(p.mean()) for p in per],
                  [float(p.std(ddof=1) / np.sqrt(len(p))) if len(p) > 1 else 0.0 for p in per], predicted,
                  table["c_het_3d"], table["c_het_normalised"], calibration["c_het_3d"])
    return calibration


def read_measured(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Particles measured on an image, a CSV with a header: centre `x`, `y` and `radius` in m
    (or `x_nm`, `y_nm`, `radius_nm`; or the `u_m`, `v_m`, `radius_m` of `taichi-dem project`,
    whose rows with accessible = 0 are left out) and `component` (A / B or 0 / 1)."""
    import csv

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file (a CSV of measured particles: x, y, radius, component)")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: no particles")
    names = set(rows[0])
    for keys, scale in ((("x", "y", "radius"), 1.0), (("x_nm", "y_nm", "radius_nm"), 1e-9),
                        (("u_m", "v_m", "radius_m"), 1.0)):
        if set(keys) <= names and "component" in names:
            break
    else:
        raise ValueError(f"{path}: columns {sorted(names)}; expected x, y, radius (m) or x_nm, y_nm, radius_nm, "
                         "and component")
    rows = [r for r in rows if r.get("accessible", "1") not in ("0", "False", "false")]
    try:
        xy = np.array([[float(r[keys[0]]), float(r[keys[1]])] for r in rows]) * scale
        radius = np.array([float(r[keys[2]]) for r in rows]) * scale
        component = np.array([{"A": 0, "B": 1, "0": 0, "1": 1}[r["component"].strip()] for r in rows])
    except (ValueError, KeyError) as exc:
        raise ValueError(f"{path}: a row that is not numbers with component A, B, 0 or 1 ({exc})") from None
    return xy, radius, component


def estimate(measured: str | Path, calibration: str | Path | dict, contact_factor: float = 1.01) -> dict:
    """The 3D c_Het and N_pc of the aggregate whose image the CSV `measured` describes
    (`read_measured`), from a calibration (a dict, a mixing_calibration.json or the study folder
    holding one): its 2D parameters (`projection.measure_2d`), and per estimate the value, its
    standard uncertainty and the 95 % interval; a 2D value outside the calibrated range is said."""
    import json

    from taichi_dem.analysis.projection import measure_2d

    if not isinstance(calibration, dict):
        path = Path(calibration)
        path = path / "mixing_calibration.json" if path.is_dir() else path
        if not path.is_file():
            raise ValueError(f"{path}: no calibration (run `taichi-dem mixing calibrate STUDY_DIR` on the study)")
        calibration = json.loads(path.read_text())
    xy, radius, component = read_measured(measured)
    measured_2d = measure_2d(xy, radius, component, contact_factor=contact_factor)
    out: dict = {"measured": measured_2d, "warnings": []}
    fit = calibration["c_het_3d"]
    x = measured_2d["c_het_normalised"]
    if np.isfinite(x):
        value, sigma, low, high = _predict(fit, x)
        out["c_het_3d"] = {"value": max(value, 0.0), "uncertainty": sigma, "interval": [max(low, 0.0), high]}
        if not fit["x_range"][0] <= x <= fit["x_range"][1]:
            out["warnings"].append(f"c_het_normalised {x:.3g} outside the calibrated range {fit['x_range']}")
    size = measured_2d["cluster_size"]
    if np.isfinite(size) and size > 0:
        value, sigma, low, high = _predict(calibration["log_n_pc"], float(np.log(size)))
        out["n_pc"] = {"value": float(np.exp(value)), "uncertainty_log": sigma,
                       "interval": [float(np.exp(low)), float(np.exp(high))]}
        n_pc = calibration["n_pc_values"]
        if np.exp(value) > max(n_pc):
            out["warnings"].append(f"N_pc beyond the largest calibrated cluster size {max(n_pc)}")
    out["level"] = calibration["level"]
    return out
