"""The table and plots of a sweep folder (docs/sweeps.md; `taichi-dem sweep-report DIR`), rebuilt
from the point folders alone: `sweep.json` (the plan and statuses that `taichi_dem.sweep` writes)
names the points, each point's `results.json` and `manifest.json` give its row.

`sweep.csv` (and `sweep.parquet` when pyarrow is installed): one row per point (per replica of a
point of run.replicas, `<point>/replica_<r>`, its seed the point's + r) with its status and
error, the seed, each axis value as given and as a number where it is one, and the headline
results in SI (HEADLINES; flags as 1 or 0). `plots/<result>_vs_<axis>.png`: each result against each numeric axis,
the mean over seeds with its standard error, one line per value of the other axes, log axes where
the values span two decades or more."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from taichi_dem.files import write_csv
from taichi_dem.pipeline import replica_folder
from taichi_dem.quantity import split_quantity
from taichi_dem.sweep import finished

# column -> where in results.json (dotted; [-1]: the last compaction pressure)
HEADLINES: dict[str, str] = {
    "particles": "analysis.particles",
    "porosity": "analysis.porosity.porosity",
    "film_height_m": "analysis.porosity.film_height_m",
    "psd_mode_m": "analysis.pore_sizes.diameter_mode_m",
    "psd_median_m": "analysis.pore_sizes.diameter_median_m",
    "coordination_total": "analysis.coordination.mean.total",
    "coordination_bonded": "analysis.coordination.mean.bonded",
    "coordination_non_bonded": "analysis.coordination.mean.non_bonded",
    "coordination_heterogeneous": "analysis.coordination.mean.heterogeneous",
    "bridges_intact": "analysis.coordination.bridges.intact",
    "bridges_broken": "analysis.coordination.bridges.broken",
    "resistance_in_plane_ohm": "analysis.resistance.in_plane.resistance_ohm",
    "resistance_through_plane_ohm": "analysis.resistance.through_plane.resistance_ohm",
    "percolating_in_plane": "analysis.resistance.in_plane.percolating",  # 1 / 0; no path: no resistance
    "percolating_through_plane": "analysis.resistance.through_plane.percolating",
    "pressure_target_Pa": "compaction.runs[-1].pressure_target_Pa",
    "hold_stress_Pa": "compaction.runs[-1].hold_stress_mean_Pa",
    "compaction_particle_steps_per_s": "compaction.runs[-1].particle_steps_per_s",
    "film_porosity_deposited": "film.porosity",  # the film stage's Monte-Carlo porosity, as deposited
    "film_height_deposited_m": "film.film_height_m",
    "peclet_median": "film.transport.peclet.median",
    "c_het": "aggregates.coordination.heterogeneous",
    "c_het_predicted": "aggregates.c_het_predicted",
}
DERIVED = ("broken_fraction", "wall_s")  # bridges_broken / all bridges; the stages' wall time (manifest)
PREDICTIONS = {"c_het": "c_het_predicted"}  # drawn into the plot of the result they predict


def lookup(data: Any, path: str) -> Any:
    """The value at a dotted path of nested dicts (`name[-1]`: the last item of a list), None
    where the path does not exist."""
    for part in path.split("."):
        name, last = (part[:-4], True) if part.endswith("[-1]") else (part, False)
        data = data.get(name) if isinstance(data, dict) else None
        if last:
            data = data[-1] if isinstance(data, list) and data else None
        if data is None:
            return None
    return data


def axis_number(value: Any) -> tuple[float, str] | None:
    """An axis value as (number, unit) where it is one: a number, a quantity string ("1 MPa"),
    or a list of them (its last item: the final target of a series); None otherwise."""
    if isinstance(value, list):
        return axis_number(value[-1]) if value else None
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return float(value), ""
    return split_quantity(value) if isinstance(value, str) else None


def axis_columns(points: list[dict[str, Any]], axes: list[str]) -> dict[str, str]:
    """The numeric column of each axis that has one: "KEY [UNIT]" (a quantity, in the unit the
    config displays it in) or "KEY (number)", from the first point with a valid config."""
    valid = [p["config"] for p in points if p["config"]]
    columns = {}
    for axis in axes:
        number = axis_number(lookup(valid[0], axis)) if valid else None
        if number is not None:
            columns[axis] = f"{axis} [{number[1]}]" if number[1] else f"{axis} (number)"
    return columns


def point_row(folder: Path, point: dict[str, Any], status: dict[str, Any], numeric: dict[str, str]) -> dict[str, Any]:
    """One table row: key, status, error, seed, the axis values as given and as numbers (in the
    `numeric` columns, from the point's resolved config) and the headline results."""
    row: dict[str, Any] = {"point": point["key"], "status": status.get("status", "not run"),
                           "error": status.get("error") or "", "seed": point["seed"]}
    for axis, value in point["values"].items():
        row[axis] = value if isinstance(value, str) else json.dumps(value)
        if axis in numeric:
            number = axis_number(lookup(point["config"], axis)) if point["config"] else None
            row[numeric[axis]] = number[0] if number else math.nan
    results = _read(folder / "results.json")
    manifest = _read(folder / "manifest.json")
    for column, path in HEADLINES.items():
        value = lookup(results, path)
        row[column] = float(value) if isinstance(value, (int, float)) else math.nan  # a flag as 1.0 or 0.0
    bridges = row["bridges_intact"] + row["bridges_broken"]
    row["broken_fraction"] = row["bridges_broken"] / bridges if bridges > 0 else math.nan
    stages = manifest.get("stages", [])
    row["wall_s"] = float(sum(s.get("wall_s", 0.0) for s in stages)) if stages else math.nan
    if row["status"] == "done" and not finished(folder):
        row["status"] = "incomplete"  # the record says done but the folder does not: trust the folder
    return row


def _read(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}


def table(out: Path, record: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """The rows of every point of the sweep in `out` (`record`: its sweep.json, read when None),
    in plan order."""
    record = _read(out / "sweep.json") if record is None else record
    status = record.get("status", {})
    numeric = axis_columns(record["points"], record["axes"])
    return [point_row(folder, point, status.get(p["key"], {}), numeric) for p in record["points"]
            for folder, point in _runs(out / "points" / p["key"], p)]


def _runs(folder: Path, point: dict[str, Any]) -> list[tuple[Path, dict[str, Any]]]:
    """The run folders of a point and what their rows say of them: the point's folder, or for a
    point of run.replicas = R (README, "Replicas") each replica's folder, its key
    <point>/replica_<r> and seed the point's + r."""
    replicas = ((point["config"] or {}).get("run") or {}).get("replicas", 1)
    if replicas == 1:
        return [(folder, point)]
    return [(replica_folder(folder, r), {**point, "key": f"{point['key']}/{replica_folder(Path(), r).name}",
                                         "seed": point["seed"] + r}) for r in range(replicas)]


def write_report(out: str | Path) -> list[Path]:
    """Write sweep.csv (sweep.parquet with pyarrow) and plots/ of the sweep in `out`; returns the
    files written."""
    from taichi_dem.analysis.plots import series_against_axis

    out = Path(out)
    record = _read(out / "sweep.json")
    rows = table(out, record)
    if not rows:
        return []
    names = list(dict.fromkeys(name for r in rows for name in r))  # a knob study's rows set one axis each
    columns = {name: [r.get(name, math.nan) for r in rows] for name in names}
    columns = {k: ([_cell(v) for v in c] if any(isinstance(v, str) for v in c) else c)
               for k, c in columns.items()}
    written = [write_csv(out / "sweep.csv", columns)]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        pass
    else:
        pq.write_table(pa.table(columns), out / "sweep.parquet")
        written.append(out / "sweep.parquet")
    for axis, axis_column in axis_columns(record["points"], record["axes"]).items():
        others = [a for a in record["axes"] if a != axis]
        for result in [*HEADLINES, *DERIVED]:
            if result in PREDICTIONS.values():
                continue
            lines = mean_over_seeds(rows, axis_column, result, others)
            if not lines:
                continue
            predicted = mean_over_seeds(rows, axis_column, PREDICTIONS[result], others) if result in PREDICTIONS else []
            name = re.sub(r"[^A-Za-z0-9_.-]", "_", f"{result}_vs_{axis}")
            written.append(series_against_axis(out / "plots" / f"{name}.png", axis_column, result, lines, predicted))
    return written


def _cell(value: Any) -> str:
    """A text column's cell: no commas (CSV), empty where the row has no value."""
    if isinstance(value, float) and math.isnan(value):
        return ""
    return str(value).replace(",", ";").replace("\n", " ")


def mean_over_seeds(rows: list[dict[str, Any]], axis_column: str, result: str,
                    others: list[str]) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per value of the other axes: (label, axis values, mean, standard error, seeds counted) of
    `result` over the finished points' seeds at each axis value; lines with no finite value
    are left out. The standard error of one seed is NaN."""
    groups: dict[str, dict[float, list[float]]] = {}
    for r in rows:  # a row without the axis (another knob of a knob study) is left out
        x, y = r.get(axis_column, math.nan), r[result]
        if r["status"] != "done" or not (math.isfinite(x) and math.isfinite(y)):
            continue
        label = ", ".join(f"{a.rsplit('.', 1)[-1]}={r[a]}" for a in others if a in r)
        groups.setdefault(label, {}).setdefault(x, []).append(y)
    lines = []
    for label, by_x in groups.items():
        xs = np.array(sorted(by_x))
        ys = [np.array(by_x[x]) for x in xs]
        mean = np.array([y.mean() for y in ys])
        sem = np.array([y.std(ddof=1) / np.sqrt(len(y)) if len(y) > 1 else math.nan for y in ys])
        lines.append((label, xs, mean, sem, np.array([len(y) for y in ys])))
    return lines
