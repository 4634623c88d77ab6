"""Shared fixtures and model generators for the tests."""

from __future__ import annotations

import itertools
import math
import os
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


def own_clock():
    """A started, silent :class:`~rhodec_mav.runtime.stall_clock.StallClock`: seconds of this
    process's own running, a stall of the host not counted — for a test's own time windows
    and its deadline checks (stop it, or let it end with its owner)."""
    from rhodec_mav.runtime.stall_clock import StallClock

    return StallClock(name="the test", warn_after=math.inf).start()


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



def three_successor_model(rng: np.random.Generator, n_states: int, n_actions: int,
                          name: str, n_obs: int = 2) -> RhoDecPOMDP:
    """A random 2-agent model of MADP's sparse shape: 3 successors per (a, s) with weights
    1 : 2 : 5, O[a, s', z] of weights 1-3, R rounded to 2 decimals, b0 uniform
    (``n_actions`` and ``n_obs`` per agent; joint indices last agent fastest)."""
    A, n_obs_joint = n_actions**2, n_obs**2
    T = np.zeros((A, n_states, n_states))
    for a in range(A):
        for s in range(n_states):
            T[a, s, rng.choice(n_states, 3, replace=False)] = (1, 2, 5)
    T /= T.sum(axis=-1, keepdims=True)
    O = rng.integers(1, 4, (A, n_states, n_obs_joint)).astype(float)  # noqa: E741
    O /= O.sum(axis=-1, keepdims=True)
    return RhoDecPOMDP(T=T, O=O, R=rng.normal(size=(n_states, A)).round(2),
                       b0=np.full(n_states, 1.0 / n_states), n_actions=(n_actions,) * 2,
                       n_observations=(n_obs,) * 2, name=name)

# ---- the order of the tests, for two pytest-xdist workers ------------------------------------

#: Roughly how long (s, on one idle core; ``pytest --durations``) the longest tests and
#: modules take, by node-id prefix. The suite runs on two pytest-xdist workers
#: (``--dist loadgroup --no-loadscope-reorder``: pyproject.toml), which take the tests in
#: collection order; sorting the long ones first (longest first) and leaving the many short
#: ones for the end lets both workers end at about the same time. Only the order depends on
#: these figures (a stale one costs balance, never a result).
LONG_TESTS: dict[str, float] = {
    "tests/e2e/test_field_faults.py::test_ground_station_restart_after_an_outage_loses_"
    "nothing[10s+30s]": 47,
    "tests/e2e/test_sector_equivalence.py": 40,  # one group: its module fixture runs once
    "tests/e2e/test_field_faults.py::test_ground_station_restart_after_an_outage_loses_"
    "nothing[1s+3s]": 17,
    "tests/sitl/test_mavproxy.py::test_mavproxy_accepts": 16,
    "tests/test_dask_executor.py": 15,  # one group: its module's LocalCluster
    "tests/e2e/test_field_faults.py::test_forged_and_replayed_status": 14,
    "tests/e2e/test_field_faults.py::test_endpoint_taken_over": 13,
    "tests/e2e/test_running_faults.py::test_log_on_dev_full": 13,
    "tests/e2e/test_demo_signals.py::test_no_child_outlives": 12,
    "tests/e2e/test_loss_and_delay.py::test_mission_completes_under_loss_and_delay[0.5]": 12,
    "tests/e2e/test_sector_mission.py::test_sector_mission_points": 11,
    "tests/e2e/test_crash_recovery.py::test_ground_station_killed_between": 11,
    "tests/e2e/test_crash_recovery.py::test_ground_station_kill_and_restart": 11,
    "tests/e2e/test_loss_full_mission.py": 10,
    "tests/test_experiments.py": 10,  # one group: its module fixtures
    "tests/e2e/test_field_faults.py::test_forged_histories_for_future": 9,
    "tests/e2e/test_loss_and_delay.py::test_mission_completes_under_loss_and_delay[0.3]": 8,
    "tests/planners/test_maa_star.py::test_maa_star_equals_brute_force_two_agents_h3": 8,
    "tests/e2e/": 5,  # the other end-to-end tests: processes that mostly wait
    "tests/sitl/": 2,
    "tests/runtime/test_big_team.py": 4,  # one group: its module fixture
}

#: Run last: its commands are background jobs at the lowest priority (below), which use what
#: CPU the other tests leave idle until then.
LAST = "tests/test_reproduction_doc.py::test_doc_table_equals"


def _weight(nodeid: str) -> float:
    if nodeid.startswith(LAST):
        return -1.0
    return max((w for prefix, w in LONG_TESTS.items() if nodeid.startswith(prefix)),
               default=0.0)


# ---- the doc's Table II commands, started early in the background -------------------------


def _worker(config: pytest.Config) -> bool:
    """Whether this process is a pytest-xdist worker (the controller runs no tests)."""
    return hasattr(config, "workerinput")


def _start_doc_tables(nodeids: list[str]) -> None:
    """When the session runs tests/test_reproduction_doc.py's command check, start its
    commands now (niced background jobs: test_reproduction_doc.start_tables)."""
    if any(nodeid.startswith(LAST) for nodeid in nodeids):
        from tests.test_reproduction_doc import start_tables

        start_tables()


@pytest.hookimpl(trylast=True)  # after -k / -m deselected what will not run
def pytest_collection_modifyitems(session, config, items) -> None:
    """Longest tests first (:data:`LONG_TESTS`), the others in collection order, the same
    order in every process (pytest-xdist checks that its workers collected alike); without
    pytest-xdist workers, start the doc's commands here."""
    order = {id(item): i for i, item in enumerate(items)}
    items.sort(key=lambda item: (-_weight(item.nodeid), order[id(item)]))
    if not _worker(config):
        _start_doc_tables([item.nodeid for item in items])


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node) -> None:
    """pytest-xdist controller: tell each worker where the doc's jobs write (the controller
    starts them, once, when the first worker has collected the doc test)."""
    from tests import test_reproduction_doc as doc

    node.workerinput[doc.DIR_VAR] = str(doc.jobs_dir())


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_node_collection_finished(node, ids) -> None:
    _start_doc_tables(list(ids))


def pytest_configure(config: pytest.Config) -> None:
    """A pytest-xdist worker finds the controller's doc jobs in the directory it was given
    (test_reproduction_doc.jobs_dir reads it from the environment)."""
    if _worker(config) and "RHODEC_DOC_TABLES_DIR" in config.workerinput:
        os.environ["RHODEC_DOC_TABLES_DIR"] = config.workerinput["RHODEC_DOC_TABLES_DIR"]


def pytest_unconfigure(config) -> None:
    """End the background jobs still running (their PIDs), whatever ended the session."""
    import sys

    mod = sys.modules.get("tests.test_reproduction_doc")
    if mod is not None:
        mod.stop_tables()


def naive_value(model, policy, b0=None):
    """Independent oracle: recursion over explicit joint histories with dict beliefs."""
    b0 = model.b0 if b0 is None else b0
    h, gamma, alpha = policy.horizon, model.discount, model.alpha
    total = 0.0

    def rec(t, prob_state, hists):
        nonlocal total
        mass = sum(prob_state)
        if mass <= 0:
            return
        b = np.array(prob_state) / mass
        if t == h:
            if alpha and model.objective.terminal:
                total -= gamma**h * alpha * mass * float(model.g(b))
            return
        ind = tuple(p.action(hh) for p, hh in zip(policy.local, hists, strict=True))
        a = model.joint_action(ind)
        total += gamma**t * sum(prob_state[s] * model.R[s, a] for s in range(model.n_states))
        if alpha and model.objective.per_step:
            total -= gamma**t * alpha * mass * float(model.g(b))
        for zi in itertools.product(*[range(k) for k in model.n_observations]):
            z = model.joint_observation(zi)
            nxt = [
                sum(prob_state[s] * model.T[a, s, s2] for s in range(model.n_states))
                * model.O[a, s2, z]
                for s2 in range(model.n_states)
            ]
            rec(t + 1, nxt, [hh + [zz] for hh, zz in zip(hists, zi, strict=True)])

    rec(0, list(b0), [[] for _ in range(model.n_agents)])
    return total


@pytest.fixture(autouse=True)
def _no_stale_log_handlers():
    """After each test, the console and file handlers an in-process entry point installed
    (``rhodec_mav.logs.setup_logging``) are removed: their stream is the test's captured
    stderr, closed once the test ends, and a thread of a later test writing to it fills the
    output with ``--- Logging error ---`` tracebacks. The root logger's level is left as is."""
    yield
    import logging

    from rhodec_mav import logs

    root = logging.getLogger()
    for h in logs._OURS:
        root.removeHandler(h)
        h.close()
    logs._OURS.clear()
