"""Matplotlib figures (PNG, written atomically). Functions take arrays, never states or configs."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker as mticker  # noqa: E402
import numpy as np  # noqa: E402

from taichi_dem.files import atomic_path  # noqa: E402


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def rg_against_n(path: str | Path, n: np.ndarray, rg_over_a: np.ndarray, df: float, kf: float,
                 target_df: float, target_kf: float) -> Path:
    """log Rg/a against log N with the target law and the fit."""
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.loglog(rg_over_a, n, "o", ms=3, alpha=0.5, label="aggregates")
    x = np.geomspace(rg_over_a.min(), rg_over_a.max(), 50)
    ax.loglog(x, target_kf * x**target_df, "k-", label=f"target Df={target_df:g}, kf={target_kf:g}")
    ax.loglog(x, kf * x**df, "r--", label=f"fit Df={df:.3f}, kf={kf:.3f}")
    ax.set_xlabel("Rg / a")
    ax.set_ylabel("N")
    ax.legend()
    return _save(fig, path)


def histograms_against_targets(path: str | Path, panels: list[tuple[str, np.ndarray, np.ndarray]]) -> Path:
    """One panel per (label, sampled values, large sample of the target distribution)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    for ax, (label, sampled, target) in zip(axes[0], panels):
        values = np.concatenate([sampled, target])
        lo, hi = float(values.min()), float(values.max())
        if hi - lo <= 1e-9 * max(abs(hi), 1.0):  # one value (a monodisperse target, up to rounding)
            lo, hi = lo - 0.5, hi + 0.5
        bins = np.linspace(lo, hi, 31)
        ax.hist(target, bins=bins, density=True, histtype="step", color="k", label="target")
        ax.hist(sampled, bins=bins, density=True, alpha=0.5, label=f"sampled ({len(sampled)})")
        ax.set_xlabel(label)
        ax.set_ylabel("probability density")
        ax.legend()
    return _save(fig, path)


def film_side_views(path: str | Path, panels: list[tuple[str, np.ndarray, tuple, float, float]]) -> Path:
    """Side views of a film next to each other (before and after a stage), one per (title, RGB
    image with row 0 at the top, its extent (x0, x1, z0, z1) in nm, the film height in nm, the
    plate height in nm or NaN): the image on nm axes, the film height dashed, the plate a grey
    band above its face."""
    x0, x1, z0, z1 = panels[0][2]
    aspect = (z1 - z0) / (x1 - x0)
    fig, axes = plt.subplots(1, len(panels), squeeze=False, sharey=True,
                             figsize=(min(3.5 * len(panels), 14), min(max(3.5 * aspect, 2.5), 9)))
    for ax, (title, image, extent, height, plate) in zip(axes[0], panels):
        ax.imshow(image, extent=extent, origin="upper", interpolation="nearest")
        ax.axhline(height, color="k", ls="--", lw=1, label=f"film height {height:.0f} nm")
        if np.isfinite(plate):
            ax.axhspan(plate, plate + 0.04 * (extent[3] - extent[2]), color="0.47", label=f"plate at {plate:.0f} nm")
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("x (nm)")
        ax.legend(loc="upper right", fontsize=7)
    axes[0][0].set_ylabel("z (nm)")
    return _save(fig, path)


def porosity_profile(path: str | Path, z: np.ndarray, profile: np.ndarray, porosity: float, height: float) -> Path:
    """Porosity per z-slice against height (nm), with the mean porosity and the film height."""
    fig, ax = plt.subplots(figsize=(4, 5))
    ax.plot(profile, z, "k-", lw=1)
    ax.axvline(porosity, color="r", ls="--", lw=1, label=f"porosity {porosity:.4f}")
    ax.axhline(height, color="b", ls=":", lw=1, label=f"film height {height:.0f} nm")
    ax.set_xlim(0, 1)
    ax.set_xlabel("porosity of the slice")
    ax.set_ylabel("z (nm)")
    ax.legend(loc="lower left")
    return _save(fig, path)


def pore_size_distribution(path: str | Path, edges: np.ndarray, volume_density: np.ndarray, mode: float) -> Path:
    """dV/dlog d of the pore diameters (nm), log axis, with the mode."""
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.stairs(volume_density, edges, color="k")
    ax.axvline(mode, color="r", ls="--", lw=1, label=f"mode {mode:.1f} nm")
    ax.set_xscale("log")
    # labels at 1, 2, 5 x 10^k only, as plain numbers: the default minor labels of a log axis
    # spanning less than a decade print over each other
    ax.xaxis.set_major_locator(mticker.LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(mticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(mticker.NullFormatter())
    ax.set_xlabel("pore diameter (nm)")
    ax.set_ylabel("dV / dlog d (pore volume fraction per decade)")
    ax.legend()
    return _save(fig, path)


def stress_against_displacement(path: str | Path, curves: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]
                                ) -> Path:
    """Plate stress (Pa) against plate displacement (m), one curve (label, phase per record,
    displacement, stress) per compaction: loading and hold solid, unloading dotted (its first
    records carry the contact damping of the lift-off); plotted in MPa and nm."""
    fig, ax = plt.subplots(figsize=(5, 4))
    for label, phase, displacement, stress in curves:
        phase, x, y = np.asarray(phase), np.asarray(displacement) * 1e9, np.asarray(stress) / 1e6
        pressing = (phase == "load") | (phase == "hold")
        line, = ax.plot(x[pressing], y[pressing], lw=1, label=label)
        ax.plot(x[phase == "unload"], y[phase == "unload"], ":", lw=1, color=line.get_color())
    ax.set_xlabel("plate displacement (nm)")
    ax.set_ylabel("plate stress (MPa)")
    ax.legend(loc="upper left")
    return _save(fig, path)


def broken_bridges_against_pressure(path: str | Path, pressures: np.ndarray, broken: np.ndarray, bridges: int,
                                    series: str) -> Path:
    """Broken sinter bridges (count and fraction of `bridges`) after each target pressure (Pa)."""
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(np.asarray(pressures) / 1e6, broken, "ko-", lw=1)
    ax.set_xlabel("target pressure (MPa)")
    ax.set_ylabel(f"broken bridges (of {bridges})")
    ax.set_title(f"series: {series}", fontsize=9)
    if bridges:
        right = ax.secondary_yaxis("right", functions=(lambda b: b / bridges, lambda f: f * bridges))
        right.set_ylabel("fraction broken")
    return _save(fig, path)


def series_against_axis(path: str | Path, x_label: str, y_label: str,
                        lines: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                        predicted: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = ()) -> Path:
    """A sweep result against one axis: per line (label, x, mean, standard error, seeds) the mean
    over seeds with error bars (none where one seed), dashed `predicted` lines alongside; log
    axes where the positive values span two decades or more."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for label, x, mean, sem, seeds in lines:
        count = f"{seeds.min()} seeds" if seeds.min() == seeds.max() else f"{seeds.min()}-{seeds.max()} seeds"
        ax.errorbar(x, mean, yerr=np.nan_to_num(sem), fmt="o-", ms=4, capsize=3,
                    label=f"{label} ({count})" if label else count)
    for label, x, mean, _, _ in predicted:
        ax.plot(x, mean, "k--", label=f"predicted {label}".strip())
    for axis, values in (("x", np.concatenate([line[1] for line in lines])),
                         ("y", np.concatenate([line[2] for line in lines]))):
        if values.size and values.min() > 0 and values.max() >= 100 * values.min():
            (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.legend(fontsize=7)
    return _save(fig, path)


def c_het_figures(folder: str | Path, n_pc: np.ndarray, mean: list[float], sem: list[float], predicted: list[float],
                  c_het_3d: np.ndarray, c_het_2d: np.ndarray, fit: dict) -> list[Path]:
    """The mixing study's figures in `folder`: c_het_3d_vs_n_pc.png (the measured 3D c_Het per
    cluster size N_pc, mean and standard error, with the analytic prediction dashed) and
    c_het_2d_vs_3d.png (per projection the 2D c_Het / c_2D against the aggregate's 3D c_Het, with
    the fitted curve and the 95 % band of single projections)."""
    folder = Path(folder)
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.errorbar(n_pc, mean, yerr=sem, fmt="o-", ms=4, capsize=3, label="aggregates (3D)")
    ax.plot(n_pc, predicted, "k--", label="prediction 4 x_A x_B (N_c - 1) / N_p")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("PCA cluster size N_pc")
    ax.set_ylabel("3D heterogeneous coordination c_Het")
    ax.legend(fontsize=8)
    first = _save(fig, folder / "c_het_3d_vs_n_pc.png")
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(c_het_3d, c_het_2d, ".", ms=2, alpha=0.3, label="projections")
    x = np.linspace(*fit["x_range"], 50)
    c = fit["coefficients"]
    line = np.polyval(c[::-1], x)
    spread = 1.96 * np.maximum(fit["spread"][0] + fit["spread"][1] * x, 0.1 * fit["residual_rms"])
    ax.plot(line, x, "r-", label=f"fit c_Het,3D = {c[0]:.3f} + {c[1]:.3f} x + {c[2]:.3f} x^2, x = c_Het,2D / c_2D")
    ax.fill_betweenx(x, line - spread, line + spread, color="r", alpha=0.15, label="95 % of single projections")
    ax.set_xlabel("3D c_Het of the aggregate")
    ax.set_ylabel("2D c_Het / c_2D of its projection")
    ax.legend(fontsize=7)
    return [first, _save(fig, folder / "c_het_2d_vs_3d.png")]
