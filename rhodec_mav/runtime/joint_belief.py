"""The ground station's joint belief over one communication period, with missing histories.

Setting: the joint belief at the period's first step t₀ is b = b_{t₀}; the period has L steps
(L = c). For every agent i the ground station knows either

* its **history** — for each step j = 0..L−1 the action a_j^i the world counted and the
  observation z_{j+1}^i it received, or ``None`` for an observation it did not receive (the
  world resolved that step without it: it counted as camera and its observation, although drawn,
  was never delivered); or
* nothing (the history packet is **missing**) — then it knows the local policy π^i the agent
  follows from t₀, whose decision rule at stage j maps the agent's own observations
  z_1^i..z_j^i of the period to its action, δ_j^i(z_{1:j}^i).

Write K for the agents with a history, M for the missing ones, and θ^M = (θ^m)_{m∈M} for the
missing agents' observation histories (θ^m ∈ Z_m^L). The joint mass of a completed period is

    p(θ^M, s_L) = Σ_{s_0..s_{L−1}} b(s_0) Π_{j<L} T[a_j, s_j, s_{j+1}] O_K,M[a_j, s_{j+1}, z_{j+1}]

with joint action a_j = (a_j^k for k∈K, δ_j^m(θ^m_{1:j}) for m∈M) and O summed over every
observation not known: the missing agents' z^m stay as history axes and the known agents'
undelivered observations are summed out. The exact posterior marginalises the missing
histories:

    b_{t₀+L}(s) = Σ_{θ^M} p(θ^M, s) / Σ_{θ^M, s'} p(θ^M, s'),

and the denominator is the probability of what *is* known (the known agents' observations) under
the missing agents' policies. Nothing is guessed: each θ^m is weighted by its probability. With
no missing agent and every observation known this is the paper's filter τ(θ_t, b) (Eq. 3); the
code then calls :func:`rhodec_mav.belief.update` step by step, the same arithmetic as the
in-process simulator, so the two agree to the last bit.

The exactness premise: a missing agent really followed π^i over the period (its packet was lost
or late). An agent that was down counted as camera in the world; if the ground station learns
that (the agent later reports the steps as missed), its history is known and no assumption is
needed.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rhodec_mav.belief import ZeroProbabilityHistory, update
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.policy import LocalPolicy

#: One known step of one agent: (action, observation or None).
KnownStep = tuple[int, int | None]


@dataclass(frozen=True)
class PeriodBelief:
    """Result of :func:`period_belief`: the posterior b_{t₀+L}, the probability of the known
    observations, and which agents were marginalised."""

    belief: np.ndarray
    probability: float
    missing: tuple[int, ...]
    exact_filter: bool  # True: every history complete, computed by belief.update


def period_belief(
    model: RhoDecPOMDP,
    b: np.ndarray,
    policies: Sequence[LocalPolicy | None],
    histories: Sequence[Sequence[KnownStep] | None],
    length: int | None = None,
) -> PeriodBelief:
    """b_{t₀+L} from b_{t₀} = ``b`` (module docstring for the maths).

    ``histories[i]``: agent i's (0-based) L known steps, or ``None`` if missing;
    ``policies[i]``: agent i's local policy from t₀ (needed only where the history is missing;
    stage j of the policy is step t₀ + j). ``length``: L (defaults to the known histories'
    length; required when every history is missing). Raises :class:`ZeroProbabilityHistory` if
    the known observations are impossible, ``ValueError`` for inconsistent arguments.
    """
    n = model.n_agents
    if len(histories) != n or len(policies) != n:
        raise ValueError(f"need {n} histories and {n} policies, got {len(histories)}, "
                         f"{len(policies)}")
    lengths = {len(h) for h in histories if h is not None}
    if length is None:
        if len(lengths) != 1:
            raise ValueError(f"cannot tell the period length from histories of lengths "
                             f"{sorted(lengths)}; pass length=")
        L = lengths.pop()
    else:
        L = int(length)
        if lengths - {L}:
            raise ValueError(f"histories of lengths {sorted(lengths)} for a period of {L}")
    missing = tuple(i for i in range(n) if histories[i] is None)
    for m in missing:
        pol = policies[m]
        if pol is None:
            raise ValueError(f"agent {m} has neither a history nor a policy")
        if pol.horizon < L:
            raise ValueError(f"agent {m}'s policy has {pol.horizon} stages, the period {L}")
        if pol.n_observations != model.n_observations[m]:
            raise ValueError(f"agent {m}'s policy has {pol.n_observations} observations")
    b = np.asarray(b, dtype=float)
    complete = not missing and all(z is not None for h in histories if h for _, z in h)
    if complete:
        post, prob = b, 1.0
        for j in range(L):
            acts = [int(histories[i][j][0]) for i in range(n)]  # type: ignore[index]
            obs = [int(histories[i][j][1]) for i in range(n)]  # type: ignore[index, arg-type]
            post, eta = update(model, post, model.joint_action(acts), model.joint_observation(obs))
            prob *= float(eta)
        return PeriodBelief(post, prob, (), True)
    if model.factored and not model.joint_kernel_pays:
        # a big team: the missing histories summed out by classes (class_belief.py)
        from rhodec_mav.runtime.class_belief import class_mass

        mass = class_mass(model, b, policies, histories, L)
    else:
        mass = _period_mass(model, b, policies, histories, L, missing).reshape(
            -1, model.n_states).sum(axis=0)
    total = float(mass.sum())
    if not total > 0.0:
        raise ZeroProbabilityHistory(
            "the known observations of the period have probability zero under the missing "
            "agents' policies")
    return PeriodBelief(mass / total, total, missing, False)


def _period_mass(
    model: RhoDecPOMDP,
    b: np.ndarray,
    policies: Sequence[LocalPolicy | None],
    histories: Sequence[Sequence[KnownStep] | None],
    L: int,
    missing: tuple[int, ...],
) -> np.ndarray:
    """p[θ^{m_1}, …, θ^{m_k}, s] after L steps (module docstring); θ^m is the history index
    h_{j+1} = h_j·|Z_m| + z (policy.py's convention)."""
    n, S = model.n_agents, model.n_states
    Zs = model.n_observations
    # [a, s, z1..zn, s'] of a joint model; a factored one multiplies its factors in per step
    kernel = None if model.factored else model.TO.reshape(model.n_joint_actions, S, *Zs, S)
    p = b.reshape((1,) * len(missing) + (S,)).copy()
    for j in range(L):
        new_shape = tuple(p.shape[k] * Zs[m] for k, m in enumerate(missing)) + (S,)
        out = np.zeros(new_shape)
        for hs in itertools.product(*(range(p.shape[k]) for k in range(len(missing)))):
            mass = p[hs]
            if not mass.any():
                continue
            acts = []
            for i in range(n):
                h = histories[i]
                if h is None:
                    pol = policies[i]
                    assert pol is not None
                    acts.append(int(pol.rules[j][hs[missing.index(i)]]))
                else:
                    acts.append(int(h[j][0]))
            if kernel is None:
                out[_slots(hs, missing, Zs)] += _factored_step(
                    model, mass, model.joint_action(acts), histories, j)
                continue
            q = np.tensordot(mass, kernel[model.joint_action(acts)], axes=(0, 0))  # [z.., s']
            # Select known observations, sum out undelivered ones, keep the missing agents'.
            index: list[int | slice] = []
            sum_axes = []
            for i in range(n):
                h = histories[i]
                if h is None:
                    index.append(slice(None))
                elif h[j][1] is None:
                    index.append(slice(None))
                    sum_axes.append(i)
                else:
                    index.append(int(h[j][1]))  # type: ignore[arg-type]
            # Sum the undelivered axes first (they are counted before integer indexing drops
            # axes, so compute positions on the full array).
            if sum_axes:
                q = q.sum(axis=tuple(sum_axes), keepdims=True)
                for ax in sum_axes:
                    index[ax] = 0
            sel = q[tuple(index)]  # [Z_m for m in missing..., s']
            target = tuple(
                slice(hs[k] * Zs[m], (hs[k] + 1) * Zs[m]) for k, m in enumerate(missing))
            out[target] += sel
        p = out
    return p


def _slots(hs: tuple[int, ...], missing: tuple[int, ...], Zs: Sequence[int]) -> tuple[slice, ...]:
    return tuple(slice(hs[k] * Zs[m], (hs[k] + 1) * Zs[m]) for k, m in enumerate(missing))


def _factored_step(
    model: RhoDecPOMDP, mass: np.ndarray, a: int,
    histories: Sequence[Sequence[KnownStep] | None], j: int,
) -> np.ndarray:
    """[Z_m for m missing…, s'] = P(s' | mass, a) · Π_{i known} O_i[a, s', z_i] ⊗_{m missing}
    O_m[a, s', ·] for a factored model; an undelivered observation's factor sums to 1 and is
    left out (the joint kernel's sum over that axis)."""
    sel = model.transition_left(mass, a)  # [s']
    for i, h in enumerate(histories):
        if h is None:  # missing agent: its observation becomes a history axis
            sel = sel[..., None, :] * model.factors_zt[i][a]
        elif h[j][1] is not None:
            sel = sel * model.factors_zt[i][a, int(h[j][1])]  # type: ignore[arg-type]
    return sel


def step_belief(
    model: RhoDecPOMDP, b: np.ndarray, actions: Sequence[int],
    observations: Sequence[int | None],
) -> tuple[np.ndarray, float]:
    """One step τ(b, a, z) where some agents' observations are unknown (``None``): they are
    summed out, b'(s') ∝ Σ_{z unknown} O[a, s', z] Σ_s T[a, s, s'] b(s). With every observation
    known this is :func:`rhodec_mav.belief.update` itself."""
    hist = [[(int(a), None if z is None else int(z))] for a, z in
            zip(actions, observations, strict=True)]
    r = period_belief(model, b, [None] * model.n_agents, hist, 1)
    return r.belief, r.probability
