"""Size distributions: primary-particle radius and particles per aggregate.

Three kinds, each sampled by inverse CDF from a numpy Generator (the run's seed):

- `Tabulated`: discrete values with number probabilities (default: the thesis tables shipped as
  `taichi_dem/data/size_distributions.csv`, kinds ``primary_radius_nm`` and ``aggregate_size``);
- `Lognormal`: geometric mean x_g and geometric standard deviation sigma_g, truncated to
  [lo, hi]; ``integer=True`` rounds to whole numbers (particles per aggregate);
- `Monodisperse`: one value;
- `MobilityCounts`: particles per aggregate from a distribution of mobility diameters.

Values are in the unit the caller chooses (SI metres for radii, counts for sizes).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.special import ndtr, ndtri

DEFAULT_TABLE = "taichi_dem/data/size_distributions.csv"


class SizeTableError(ValueError):
    """A size table that is not a probability distribution over sorted, distinct values."""


@dataclass(frozen=True, eq=False)
class Tabulated:
    """Discrete distribution: P(value[k]) = probability[k] / sum(probability)."""

    values: np.ndarray
    probabilities: np.ndarray
    source: str = "<table>"

    def __post_init__(self) -> None:
        v = np.asarray(self.values, dtype=np.float64)
        p = np.asarray(self.probabilities, dtype=np.float64)
        where = f"size table {self.source}"
        if v.ndim != 1 or v.shape != p.shape or len(v) == 0:
            raise SizeTableError(f"{where}: needs equally long, non-empty value and probability columns")
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(p))):
            raise SizeTableError(f"{where}: values and probabilities must be finite numbers")
        if np.any(p < 0):
            raise SizeTableError(f"{where}: negative probability {p[p < 0][0]} at value {v[p < 0][0]}")
        if p.sum() <= 0:
            raise SizeTableError(f"{where}: probabilities sum to zero")
        if np.any(np.diff(v) == 0):
            raise SizeTableError(f"{where}: duplicate value {v[1:][np.diff(v) == 0][0]}")
        if np.any(np.diff(v) < 0):
            raise SizeTableError(f"{where}: values must be sorted ascending")
        if np.any(v <= 0):
            raise SizeTableError(f"{where}: values must be positive")
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "probabilities", p / p.sum())

    @property
    def cdf(self) -> np.ndarray:
        return np.cumsum(self.probabilities)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n values by inverse CDF of uniform numbers."""
        index = np.searchsorted(self.cdf, rng.uniform(size=n), side="right")
        return self.values[np.minimum(index, len(self.values) - 1)]

    def mean(self) -> float:
        return float((self.values * self.probabilities).sum())

    def scaled(self, factor: float) -> "Tabulated":
        """Same probabilities, values times `factor` (e.g. nm -> m)."""
        return Tabulated(self.values * factor, self.probabilities, self.source)


@dataclass(frozen=True)
class Lognormal:
    """ln x normal with mean ln(geometric_mean) and deviation ln(sigma_g), truncated to [lo, hi]."""

    geometric_mean: float
    sigma_g: float
    lo: float = 0.0
    hi: float = float("inf")
    integer: bool = False

    def _bounds(self) -> tuple[float, float]:
        s = np.log(self.sigma_g)
        lo = ndtr((np.log(self.lo) - np.log(self.geometric_mean)) / s) if self.lo > 0 else 0.0
        hi = ndtr((np.log(self.hi) - np.log(self.geometric_mean)) / s) if np.isfinite(self.hi) else 1.0
        return float(lo), float(hi)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        u = rng.uniform(size=n)
        if self.sigma_g == 1.0:
            x = np.full(n, self.geometric_mean)
        else:
            lo, hi = self._bounds()
            x = self.geometric_mean * np.exp(np.log(self.sigma_g) * ndtri(lo + (hi - lo) * u))
        x = np.clip(x, self.lo, self.hi)
        return np.maximum(np.rint(x), 1.0) if self.integer else x


@dataclass(frozen=True)
class Monodisperse:
    value: float

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        rng.uniform(size=n)  # keep the stream aligned with the other kinds
        return np.full(n, float(self.value))


def mobility_radius_of(counts, primary_radius, fractal_dimension: float, prefactor: float) -> np.ndarray:
    """The mobility fractal law N = k_fm (r_m / a)^D_fm inverted: r_m = a (N / k_fm)^(1 / D_fm)
    (the unit of a)."""
    return np.asarray(primary_radius, dtype=np.float64) * (np.asarray(counts, dtype=np.float64) / prefactor) ** (
        1.0 / fractal_dimension)


@dataclass(frozen=True)
class MobilityCounts:
    """Particles per aggregate from a distribution of mobility diameters d_m (m, `diameters`)
    by the mobility fractal law N = k_fm (r_m / a)^D_fm, r_m = d_m / 2, a the primary-particle
    radius (m); rounded, clipped to [lo, hi] (docs/mobility.md, "Sizes")."""

    diameters: "Distribution"
    fractal_dimension: float
    prefactor: float
    primary_radius: float
    lo: float = 1.0
    hi: float = float("inf")

    def counts(self, diameters: np.ndarray) -> np.ndarray:
        """N of mobility diameters d_m (m)."""
        n = self.prefactor * (0.5 * np.asarray(diameters, dtype=np.float64) / self.primary_radius) ** self.fractal_dimension
        return np.clip(np.maximum(np.rint(n), 1.0), self.lo, self.hi)

    def diameters_of(self, counts: np.ndarray) -> np.ndarray:
        """The law inverted: d_m = 2 a (N / k_fm)^(1 / D_fm), m."""
        return 2.0 * mobility_radius_of(counts, self.primary_radius, self.fractal_dimension, self.prefactor)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.counts(self.diameters.sample(rng, n))


Distribution = Tabulated | Lognormal | Monodisperse | MobilityCounts


def read_table(path: str | Path | None, kind: str) -> Tabulated:
    """Rows of `kind` from a CSV with columns kind,value,probability ('#' comments).
    None reads the default thesis table shipped with the package."""
    if path is None:
        text = resources.files("taichi_dem").joinpath("data/size_distributions.csv").read_text(encoding="utf-8")
        source = DEFAULT_TABLE
    else:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise SizeTableError(f"size table {path}: cannot read ({exc.strerror})") from None
        source = str(path)
    rows = [r for r in csv.reader(line for line in text.splitlines() if line.strip() and not line.startswith("#"))]
    if not rows or [c.strip() for c in rows[0]] != ["kind", "value", "probability"]:
        raise SizeTableError(f"size table {source}: the header must be 'kind,value,probability'")
    values, probs = [], []
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != 3:
            raise SizeTableError(f"size table {source}: row {number} has {len(row)} columns, expected 3")
        if row[0].strip() == kind:
            try:
                values.append(float(row[1]))
                probs.append(float(row[2]))
            except ValueError:
                raise SizeTableError(f"size table {source}: row {number} is not numeric: {row}") from None
    if not values:
        raise SizeTableError(f"size table {source}: no rows of kind {kind!r}")
    return Tabulated(np.array(values), np.array(probs), f"{source} ({kind})")
