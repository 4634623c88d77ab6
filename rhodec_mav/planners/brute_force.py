"""Exhaustive search over all deterministic joint policies (for tiny problems and tests).

Every joint policy π = (π^1, …, π^n) is enumerated and valued by exact forward evaluation
(:func:`rhodec_mav.policy.evaluate_batch`, vectorised over chunks of policies); the best is
returned. It shares no code with MAA*'s heuristics or Bayesian-game solver, which is what makes
it a cross-check. The number of joint policies is Π_i |A_i|^((|Z_i|^h − 1)/(|Z_i| − 1)).
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.base import PlannerError, Solution
from rhodec_mav.policy import JointPolicy, LocalPolicy, count_local_policies, evaluate_batch

#: Joint policies the brute force agrees to enumerate.
MAX_JOINT_POLICIES = 2_000_000
CHUNK = 2048


def local_policies(n_actions: int, n_observations: int, horizon: int) -> list[LocalPolicy]:
    """All deterministic local policies of one agent, in lexicographic order of actions."""
    sizes = [n_observations**t for t in range(horizon)]
    out = []
    for flat in itertools.product(range(n_actions), repeat=sum(sizes)):
        rules, k = [], 0
        for size in sizes:
            rules.append(np.array(flat[k : k + size], dtype=np.int64))
            k += size
        out.append(LocalPolicy(tuple(rules), n_observations))
    return out


class BruteForce:
    """Optimal by enumeration; refuses problems with more than ``max_policies`` joint policies."""

    name = "brute-force"

    def __init__(self, max_policies: int = MAX_JOINT_POLICIES) -> None:
        self.max_policies = max_policies

    def solve(
        self, model: RhoDecPOMDP, horizon: int, b0: np.ndarray, deadline: float | None = None
    ) -> Solution:
        """Enumerate every joint policy (``deadline`` is not supported: it is exhaustive)."""
        start = time.perf_counter()
        counts = [
            count_local_policies(na, no, horizon)
            for na, no in zip(model.n_actions, model.n_observations, strict=True)
        ]
        total = math.prod(counts)
        if total > self.max_policies:
            raise PlannerError(
                f"brute force would enumerate {total} joint policies (> {self.max_policies})"
            )
        per_agent = [
            local_policies(na, no, horizon)
            for na, no in zip(model.n_actions, model.n_observations, strict=True)
        ]
        best_v, best_pi = -math.inf, None
        it = itertools.product(*per_agent)
        while True:
            chunk = [JointPolicy(tuple(c)) for c in itertools.islice(it, CHUNK)]
            if not chunk:
                break
            values = [e.value for e in evaluate_batch(model, chunk, b0)]
            k = int(np.argmax(values))
            if values[k] > best_v:
                best_v, best_pi = values[k], chunk[k]
        assert best_pi is not None
        stats: dict[str, float | int | str] = {
            "joint_policies": total,
            "seconds": time.perf_counter() - start,
        }
        return Solution(best_pi, best_v, best_v, stats, model.objective.value, self.name, horizon)
