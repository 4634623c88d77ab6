"""The experiments' Student-t confidence intervals against SciPy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import special
from scipy import stats as sps

from rhodec_mav.experiments.stats import (
    regularized_incomplete_beta,
    student_t_cdf,
    student_t_quantile,
    summarize,
)


@pytest.mark.parametrize("dof", [1, 2, 5, 9, 49, 99, 1000])
@pytest.mark.parametrize("p", [0.6, 0.9, 0.975, 0.995])
def test_t_quantile_matches_scipy(dof, p):
    assert student_t_quantile(p, dof) == pytest.approx(sps.t.ppf(p, dof), rel=1e-8)
    assert student_t_quantile(1 - p, dof) == pytest.approx(sps.t.ppf(1 - p, dof), rel=1e-8)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.1, 20), st.floats(0.1, 20), st.floats(0.0, 1.0))
def test_incomplete_beta_matches_scipy(a, b, x):
    assert regularized_incomplete_beta(a, b, x) == pytest.approx(
        special.betainc(a, b, x), abs=1e-10
    )


@settings(max_examples=40, deadline=None)
@given(st.floats(-30, 30), st.integers(1, 200))
def test_t_cdf_matches_scipy(t, dof):
    assert student_t_cdf(t, dof) == pytest.approx(sps.t.cdf(t, dof), abs=1e-10)


def test_summary_is_the_t_interval_of_the_mean():
    x = np.random.default_rng(0).normal(-60, 20, size=50)
    s = summarize(x)
    lo, hi = sps.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=sps.sem(x))
    assert s.n == 50 and s.mean == pytest.approx(x.mean())
    assert s.std == pytest.approx(x.std(ddof=1))
    assert s.ci95 == pytest.approx((hi - lo) / 2, rel=1e-9)
    assert summarize([3.0]).ci95 == 0.0 and np.isnan(summarize([]).mean)
    assert s.format() == f"{x.mean():.1f} ± {(hi - lo) / 2:.1f}"
