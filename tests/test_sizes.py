import numpy as np
import pytest
from scipy import stats

from taichi_dem.generation.sizes import Lognormal, Monodisperse, SizeTableError, Tabulated, read_table


def discrete_ks_pvalue(sample, table):
    """Kolmogorov-Smirnov test of a sample against a discrete table: D = sup |ECDF - CDF| over the
    support, p from the continuous KS distribution (conservative for discrete data)."""
    ecdf = np.searchsorted(np.sort(sample), table.values, side="right") / len(sample)
    d = np.abs(ecdf - table.cdf).max()
    return stats.kstwo.sf(d, len(sample))


def test_default_tables():
    radius = read_table(None, "primary_radius_nm")
    size = read_table(None, "aggregate_size")
    assert radius.values[0] == 1.5 and radius.values[-1] == 11.5 and len(radius.values) == 21
    assert radius.values[np.argmax(radius.probabilities)] == 4.0  # mode 4.0 nm (the size table)
    assert size.values[0] == 13 and size.values[-1] == 128
    assert size.values[np.argmax(size.probabilities)] == 29  # mode 29
    assert size.mean() == pytest.approx(41.5, abs=0.1)  # mean 41.5
    assert radius.probabilities.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("kind", ["primary_radius_nm", "aggregate_size"])
def test_sampling_matches_the_table_ks(kind):
    table = read_table(None, kind)
    sample = table.sample(np.random.default_rng(123), 20_000)
    assert set(np.unique(sample)) <= set(table.values)
    assert discrete_ks_pvalue(sample, table) > 0.01
    # the test can fail: a sample of a shifted table is rejected
    shifted = Tabulated(table.values, np.roll(table.probabilities, 2))
    wrong = shifted.sample(np.random.default_rng(123), 20_000)
    assert discrete_ks_pvalue(wrong, table) < 1e-6


def test_lognormal_truncated_ks():
    d = Lognormal(4.47, 1.45, 1.5, 11.5)
    sample = d.sample(np.random.default_rng(5), 20_000)
    assert sample.min() >= 1.5 and sample.max() <= 11.5
    ref = stats.truncnorm((np.log(1.5) - np.log(4.47)) / np.log(1.45), (np.log(11.5) - np.log(4.47)) / np.log(1.45),
                          loc=np.log(4.47), scale=np.log(1.45))
    assert stats.kstest(np.log(sample), ref.cdf).pvalue > 0.01


def test_lognormal_integer_and_monodisperse():
    counts = Lognormal(36.7, 1.65, 13, 128, integer=True).sample(np.random.default_rng(1), 1000)
    assert np.all(counts == np.rint(counts)) and counts.min() >= 13 and counts.max() <= 128
    np.testing.assert_array_equal(Monodisperse(5.0).sample(np.random.default_rng(1), 4), [5.0] * 4)


@pytest.mark.parametrize("values, probs, match", [
    ([1, 2, 3], [0.5, -0.1, 0.6], "negative"),
    ([1, 2, 3], [0, 0, 0], "sum to zero"),
    ([1, 3, 2], [1, 1, 1], "sorted"),
    ([1, 2, 2], [1, 1, 1], "duplicate"),
    ([1, 2], [1, 1, 1], "equally long"),
    ([0, 1], [1, 1], "positive"),
])
def test_bad_tables(values, probs, match):
    with pytest.raises(SizeTableError, match=match):
        Tabulated(np.array(values, float), np.array(probs, float))


def test_bad_table_files(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("kind,value\nx,1\n")
    with pytest.raises(SizeTableError, match="header"):
        read_table(p, "x")
    p.write_text("kind,value,probability\naggregate_size,10,0.5\naggregate_size,9,0.5\n")
    with pytest.raises(SizeTableError, match="sorted"):
        read_table(p, "aggregate_size")
    with pytest.raises(SizeTableError, match="no rows of kind"):
        read_table(p, "primary_radius_nm")
    with pytest.raises(SizeTableError, match="cannot read"):
        read_table(tmp_path / "missing.csv", "x")
