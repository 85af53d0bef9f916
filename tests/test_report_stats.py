"""Wilson, bootstrap and SD/CV against textbook values and independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dodgelab.report.stats import (
    bootstrap_mean_interval,
    group_seed,
    rate_dispersion,
    wilson_interval,
)


@pytest.mark.parametrize(("k", "n", "lo", "hi"), [
    # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (Wilson score, no correction)
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0000, 0.1611),
    (1, 29, 0.0061, 0.1718),
])
def test_wilson_matches_newcombe_table(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got[0] == pytest.approx(lo, abs=6e-5)
    assert got[1] == pytest.approx(hi, abs=6e-5)


def test_wilson_edges_and_symmetry():
    assert wilson_interval(10, 10)[1] == 1.0
    assert wilson_interval(0, 10)[0] == 0.0
    a, b = wilson_interval(3, 10)
    c, d = wilson_interval(7, 10)
    assert a == pytest.approx(1 - d) and b == pytest.approx(1 - c)
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    with pytest.raises(ValueError):
        wilson_interval(11, 10)


def test_bootstrap_is_deterministic_and_matches_a_plain_resampling():
    x = np.random.default_rng(1).normal(0.8, 0.3, 30)
    a = bootstrap_mean_interval(x, seed=5, resamples=2000)
    assert a == bootstrap_mean_interval(x, seed=5, resamples=2000)
    assert a != bootstrap_mean_interval(x, seed=6, resamples=2000)
    # the same draws, written out independently
    rng = np.random.default_rng(5)
    idx = rng.integers(0, 30, size=(2000, 30))
    means = np.array([x[i].mean() for i in idx])
    assert a == pytest.approx(tuple(np.quantile(means, [0.025, 0.975])), rel=1e-12)
    # and it is a sensible 95 % interval: about mean ± 1.96 s/√n
    half = 1.96 * x.std(ddof=1) / math.sqrt(30)
    assert a[0] < x.mean() < a[1]
    assert (a[1] - a[0]) == pytest.approx(2 * half, rel=0.2)


def test_bootstrap_group_seeds_are_stable_and_distinct():
    x = [0.1, 0.5, 0.9, 1.3, 0.2]
    s1 = bootstrap_mean_interval(x, seed=group_seed("uad"))
    assert s1 == bootstrap_mean_interval(x, seed=group_seed("uad"))
    assert s1 != bootstrap_mean_interval(x, seed=group_seed("uad-nospatial"))
    assert bootstrap_mean_interval([0.7]) == (0.7, 0.7)
    assert all(math.isnan(v) for v in bootstrap_mean_interval([]))


def test_rate_dispersion_sample_sd_and_cv():
    rates = [0.952, 0.952, 0.904]  # the paper's occlusion rates (Table V)
    d = rate_dispersion(rates)
    assert d.mean == pytest.approx(0.936)
    assert d.sd == pytest.approx(np.std(rates, ddof=1))
    assert d.cv == pytest.approx(np.std(rates, ddof=1) / 0.936)
    assert rate_dispersion(rates, ddof=0).sd == pytest.approx(np.std(rates))
    assert math.isnan(rate_dispersion([0.5]).sd)
