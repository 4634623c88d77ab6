"""The horizon ladder: a start for horizon h from the answer at horizon h − 1.

JESP ends at a Nash equilibrium of the team, and which one depends on the start: on the MAV
domain the paper's heuristic policies, sorted by their own value, lead the alternating best
responses into local optima 2–5 % below the optimum (2 MAVs h5, 3 MAVs h4, 4 MAVs h3), while
the same search one horizon shorter is 16–128× cheaper per best response. The ladder solves
horizon h − 1 first (recursively, from h − 2, …) and restarts its answer one step later:

given π' = (π'^1, …, π'^n) of horizon h − 1 with rules δ'^i_t over agent i's own observation
histories (z^i_1, …, z^i_t), :func:`prepend_stage` returns π of horizon h with

    δ^i_0 = δ'^i_0,        δ^i_t(z^i_1, z^i_2, …, z^i_t) = δ'^i_{t−1}(z^i_2, …, z^i_t),  t ≥ 1,

i.e. every agent takes π'`s first action, then plays π' from its root, ignoring its first
observation. When the problem is nearly stationary over one step (the MAV domain: b0 is the
stationary distribution of the target's motion, and ρ is the same at every stage under the
``paper`` objective), the last h − 1 stages of π are worth about V_{h−1}(π') from b_1 ≈ b0,
so π is a near-optimal start whose only mismatch is the first observation's information,
which the best responses at horizon h then add. Measured (``benchmarks/scale.py
--known-optima``, docs/approximate.md): the prepended start alone is within 1 % of the
optimum on 2 MAVs paper h5, 3 MAVs paper h4 and final h3, before any best response at h.

In history-index terms (histories are base-|Z_i| numbers, the first observation most
significant): the stage-t rule of π is the stage-(t − 1) rule of π' tiled |Z_i| times.
"""

from __future__ import annotations

import numpy as np

from rhodec_mav.policy import JointPolicy, LocalPolicy


def prepend_local(policy: LocalPolicy) -> LocalPolicy:
    """One agent's part of :func:`prepend_stage` (module docstring)."""
    no = policy.n_observations
    rules = (policy.rules[0],) + tuple(np.tile(r, no) for r in policy.rules)
    return LocalPolicy(rules, no)


def prepend_stage(policy: JointPolicy) -> JointPolicy:
    """π of horizon h from π' of horizon h − 1: π'`s first action, then π' restarted after
    the first observation (module docstring).

    Parameters
    ----------
    policy : π', a joint policy of horizon ≥ 1
    """
    return JointPolicy(tuple(prepend_local(lp) for lp in policy.local))
