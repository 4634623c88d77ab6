"""Bad input never crashes or hangs (issue #8): the packet decoders, the mission TOML loader and
the ``.dpomdp`` parser answer fuzzed input with a value or their one clear error, and
numerically hostile models give clear errors or bounded work. About 2 000 fuzz cases here;
``benchmarks/fuzz.py`` runs ≥ 100 000."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rhodec_mav.domains.dpomdp import MAX_TENSOR_ENTRIES, DPOMDPError, parse_dpomdp
from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners import MAAStar, solve
from rhodec_mav.planners.base import PlannerError
from tests import fuzz_targets as F


def fuzz(n: int) -> settings:
    """Settings of one fuzz test: ``n`` cases, reproducible, no per-case deadline (the targets
    time every case themselves)."""
    return settings(max_examples=n, deadline=None, database=None, derandomize=True,
                    suppress_health_check=list(HealthCheck))


@fuzz(1000)
@given(F.packet_inputs, st.sampled_from(F.KEY_CHOICES), st.booleans())
def test_packet_decoder_fuzz(data: bytes, key: str | None, loose: bool) -> None:
    F.decode_target(data, key, loose)


@fuzz(500)
@given(F.mission_inputs)
def test_mission_loader_fuzz(text: str) -> None:
    F.mission_target(text, Path("."))


@fuzz(500)
@given(F.dpomdp_inputs)
def test_dpomdp_parser_fuzz(text: str) -> None:
    F.dpomdp_target(text)


def test_fuzz_targets_report_crashes() -> None:
    """The harness itself must catch an unexpected exception (else these tests cannot fail)."""
    with pytest.raises(F.FuzzFailure, match="crashed with ZeroDivisionError"):
        F._timed("x", b"", lambda: str(1 / 0))
    assert F.decode_target(F.msg.encode(F.VALID_PACKETS[1]), None, False) == "ok"
    assert F.mission_target(F.MISSION_TEXT, Path(".")) == "ok"


def test_oversized_dpomdp_is_refused_at_once() -> None:
    """A file declaring 10⁹ states used to allocate until the machine ran out of memory."""
    head = "agents: 2\ndiscount: 1\nvalues: reward\nstates: {n}\nstart: uniform\n" \
           "actions:\n2\n2\nobservations:\n2\n2\n"
    t0 = time.perf_counter()
    with pytest.raises(DPOMDPError, match="more than this reader accepts"):
        parse_dpomdp(head.format(n=10**9), "big.dpomdp")
    # 3000 states: the dense T would pass the limit, so T is read sparse (only O counts up
    # front); an entry that needs the dense T is refused at its line, and a T without
    # entries is refused by the row check on the CSR (no dense T either way)
    assert 4 * 3000 * 3000 > MAX_TENSOR_ENTRIES
    with pytest.raises(DPOMDPError, match=r"big.dpomdp:12: this T entry needs the dense T"):
        parse_dpomdp(head.format(n=3000) + "T: * :\nuniform\n", "big.dpomdp")
    with pytest.raises(DPOMDPError, match="no entry of the file sets this row"):
        parse_dpomdp(head.format(n=3000), "big.dpomdp").to_model()
    assert time.perf_counter() - t0 < 1.0


# ---- numerically hostile models ---------------------------------------------------------------


def _two_state(eps: float, o_zero: bool = False) -> RhoDecPOMDP:
    S, A, Z = 2, 4, 4
    T = np.full((A, S, S), 0.5)
    O = np.full((A, S, Z), 0.25)
    O[:, 0, :] = [1 - 3 * eps, eps, eps, eps]
    if o_zero:  # observations that are impossible in a state
        O[:, 0, :] = [0.5, 0.5, 0.0, 0.0]
        O[:, 1, :] = [0.0, 0.0, 0.5, 0.5]
    b0 = np.array([1 - eps, eps])
    return RhoDecPOMDP(T=T, O=O, R=np.zeros((S, A)), b0=b0, n_actions=(2, 2),
                       n_observations=(2, 2), alpha=1.0)


@pytest.mark.parametrize("eps", [1e-300, 5e-324, 0.0])
def test_tiny_probabilities_give_finite_values(eps: float) -> None:
    sol = solve(MAAStar(), _two_state(eps), 3)
    assert np.isfinite(sol.value) and sol.value <= sol.upper_bound + 1e-9
    assert sol.value == pytest.approx(solve(MAAStar(), _two_state(0.0), 3).value, abs=1e-9)


def test_zero_probability_observations() -> None:
    sol = solve(MAAStar(), _two_state(0.1, o_zero=True), 3)
    assert np.isfinite(sol.value)


def test_zero_probability_b0_entries_and_rows_are_clear_errors() -> None:
    from rhodec_mav.model import ModelError

    T = np.full((4, 2, 2), 0.5)
    O = np.full((4, 2, 4), 0.25)
    with pytest.raises(ModelError):
        RhoDecPOMDP(T=T, O=O * 0, R=np.zeros((2, 4)), b0=np.array([0.5, 0.5]),
                    n_actions=(2, 2), n_observations=(2, 2))
    with pytest.raises(ModelError):
        RhoDecPOMDP(T=T, O=O, R=np.zeros((2, 4)), b0=np.array([1e-300, 0.0]),
                    n_actions=(2, 2), n_observations=(2, 2))


@pytest.mark.parametrize("h", [8, 50, 10**6])
def test_huge_horizons_are_refused_at_once(h: int) -> None:
    """These used to run for 25-50 s and then die of MemoryError (32 GiB requested)."""
    t0 = time.perf_counter()
    with pytest.raises(PlannerError, match=f"horizon {h} is too large"):
        solve(MAAStar(), mav_tracking_model(), h, deadline=1.0)
    assert time.perf_counter() - t0 < 0.5


def test_large_allowed_horizon_is_bounded_by_the_deadline() -> None:
    t0 = time.perf_counter()
    sol = solve(MAAStar(), mav_tracking_model(), 6, deadline=0.5)
    assert np.isfinite(sol.value) and sol.stats.get("stopped") in ("deadline", None)
    assert time.perf_counter() - t0 < 10.0
