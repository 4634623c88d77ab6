"""Shared fixtures and model generators for the tests."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rhodec_mav.model import RhoDecPOMDP, one_minus_max, one_minus_sum_squares, shannon_entropy

REPO = Path(__file__).resolve().parents[1]
PROBLEMS = REPO.parent / "shared" / "problems"


@pytest.fixture(scope="session")
def problems_dir() -> Path:
    """The MADP problem files (``../shared/problems``); tests that read them skip without.

    Tests of planners use the generated models of :mod:`rhodec_mav.domains.benchmarks`
    instead, which run in any clone.
    """
    if not (PROBLEMS / "dectiger.dpomdp").exists():
        pytest.skip(f"MADP problem files not found at {PROBLEMS} (shared/ beside the repo)")
    return PROBLEMS


def random_model(
    rng: np.random.Generator,
    n_agents: int = 2,
    n_states: int = 2,
    n_actions: int = 2,
    n_obs: int = 2,
    alpha: float = 0.0,
    uncertainty: str = "entropy",
    objective: str = "paper",
    discount: float = 1.0,
    sparse: bool = False,
) -> RhoDecPOMDP:
    """A random model; ``sparse`` zeroes some probabilities (zero-probability histories)."""
    A = n_actions**n_agents
    Z = n_obs**n_agents

    def dist(shape: tuple[int, ...]) -> np.ndarray:
        x = rng.random(shape) ** 2
        if sparse:
            x = np.where(rng.random(shape) < 0.3, 0.0, x)
            x[..., 0] += 1e-3 * (x.sum(axis=-1) == 0)
        return x / x.sum(axis=-1, keepdims=True)

    g = {
        "entropy": shannon_entropy(),
        "1-max": one_minus_max(),
        "1-sum-squares": one_minus_sum_squares(),
        "entropy-e": shannon_entropy(math.e),
    }[uncertainty]
    return RhoDecPOMDP(
        T=dist((A, n_states, n_states)),
        O=dist((A, n_states, Z)),
        R=rng.normal(size=(n_states, A)).round(3),
        b0=dist((n_states,)),
        n_actions=(n_actions,) * n_agents,
        n_observations=(n_obs,) * n_agents,
        discount=discount,
        alpha=alpha,
        uncertainty=g,
        objective=objective,
        name="random",
    )


# ---- the doc's Table II commands, started early in the background -------------------------


@pytest.hookimpl(trylast=True)  # after -k / -m deselected what will not run
def pytest_collection_modifyitems(session, config, items) -> None:
    """When the session runs tests/test_reproduction_doc.py's command check, start its
    commands now (niced background jobs: test_reproduction_doc.start_tables)."""
    if any("test_reproduction_doc.py::test_doc_table_equals" in item.nodeid for item in items):
        from tests.test_reproduction_doc import start_tables

        start_tables()


def pytest_unconfigure(config) -> None:
    """End the background jobs still running (their PIDs), whatever ended the session."""
    import sys

    mod = sys.modules.get("tests.test_reproduction_doc")
    if mod is not None:
        mod.stop_tables()
