"""What one closed step and one closed period are, computed once for the live ground station
(:mod:`.ground_station`) and the log verification (:mod:`.replay`), so the two cannot drift.

**A step t** (the monitor, docs/runtime.md): per agent i, in this order,

1. its status packet of step t, if one arrived: (a_t^i, z_{t+1}^i, rule);
2. else the entry of step t in its history packet of period ⌊t/c⌋ (a stand-in for a lost
   status);
3. else *silent*: the world counted it as using its camera, with no observation.

The monitor's belief then moves b_t → b_{t+1} with the step's actions and the observations
received (undelivered ones summed out); observations impossible under the model are dropped
(:func:`advance_monitor`).

**A period k** closes with b_{(k+1)c} = :func:`.joint_belief.period_belief` of the known
histories, marginalising the missing ones with the rules those agents applied: epoch k's
policies — or, for an agent whose packets say it flew period k on an older epoch e (its
policy for k was late; ``runtime.continue_policy``), epoch e's stages (k − e)c … on its
observations since ec (:func:`assumed_local`); when the known observations are impossible
under those rules (an agent that did not follow them), only the actions are kept
(:func:`drop_observations`, :func:`close_period_belief`).

**Counts**: a step is *on the policy* when every agent applied it (:func:`on_policy`), *off* it
when some agent used the fallback rule, missed the step or was silent (:func:`off_policy`);
radar uses per agent and steps with every radar on (interference, :func:`radar_counts`);
:class:`StepTotals` keeps the running sums.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from rhodec_mav.belief import ZeroProbabilityHistory
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.policy import JointPolicy, LocalPolicy
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.class_belief import PredictionTooLarge
from rhodec_mav.runtime.joint_belief import PeriodBelief, period_belief, step_belief
from rhodec_mav.runtime.sampled_belief import PARTICLES, sampled_mass

if TYPE_CHECKING:
    from rhodec_mav.runtime.model_provider import ModelProvider
    from rhodec_mav.runtime.settings import RuntimeSettings

#: The rule of an agent the ground station heard nothing from for a step.
SILENT = "silent"
#: Rules that mean the agent was not on the planned policy at a step.
OFF_POLICY_RULES = ("fallback", "missed", SILENT)
#: Why a period's known observations were dropped (the ``note`` of its ``period`` record).
DROPPED_NOTE = "observations inconsistent with the missing agents' policies: dropped"
#: The note of a period whose missing histories were summed out by particles
#: (:mod:`.sampled_belief`), not exactly.
SAMPLED_NOTE = (f"missing histories estimated by {PARTICLES} seeded particles (too many "
                "history classes to sum exactly)")

#: One agent's period history: (action, observation or None) per step; None = missing.
History = list[tuple[int, int | None]] | None


@dataclass(frozen=True)
class ResolvedStep:
    """Step t as the monitor counts it (module docstring): per agent (0-based) the action, the
    observation (None: none delivered) and the rule; ``used`` = agent id → log seq of the status
    packet used (None: none), ``from_history`` = agent id → log seq of the history packet whose
    entry stood in for the status."""

    actions: tuple[int, ...]
    observations: tuple[int | None, ...]
    rules: tuple[str, ...]
    used: dict[str, int | None]
    from_history: dict[str, int]


def resolve_step(
    n_agents: int,
    camera: Sequence[int],
    status_of: Callable[[int], tuple[msg.StatusPacket, int] | None],
    entry_of: Callable[[int], tuple[msg.HistoryEntry, int] | None],
) -> ResolvedStep:
    """Resolve one step from what arrived (module docstring).

    Parameters
    ----------
    n_agents : the team size n
    camera : per agent (0-based) the index of its camera action (what a silent agent used)
    status_of : agent id (1-based) → (status packet of the step, its log seq), or None
    entry_of : agent id → (history entry of the step, the history packet's log seq), or None;
        asked only when there is no status
    """
    picked: list[tuple[int, int | None, str]] = []
    used: dict[str, int | None] = {}
    from_history: dict[str, int] = {}
    for a in range(1, n_agents + 1):
        got = status_of(a)
        sub = entry_of(a) if got is None else None
        used[str(a)] = None if got is None else got[1]
        if sub is not None:
            from_history[str(a)] = sub[1]
        known = got[0] if got is not None else (sub[0] if sub is not None else None)
        picked.append((int(camera[a - 1]), None, SILENT) if known is None
                      else (known.action, known.observation, known.rule))
    acts, obs, rules = zip(*picked, strict=True) if picked else ((), (), ())
    return ResolvedStep(tuple(acts), tuple(obs), tuple(rules), used, from_history)


def advance_monitor(provider: ModelProvider, default_model: RhoDecPOMDP, c: int, t: int,
                    belief: np.ndarray, actions: Sequence[int],
                    observations: Sequence[int | None]) -> tuple[np.ndarray, float, np.ndarray]:
    """The monitor at step t: (b_t, ρ(b_t, a_t), b_{t+1}).

    M = the provider's model of epoch ⌊t/c⌋ (``default_model`` while it has none);
    b_t = ``provider.step_prior(t, belief)`` with ``belief`` the filtered belief after step
    t − 1; b_{t+1} = the exact step update on M with the observations received, or with none
    when they are impossible under M.
    """
    model = provider.model(t // c) or default_model
    b = provider.step_prior(t, belief)
    rho = float(model.rho(b, model.joint_action(list(actions))))
    try:
        post, _ = step_belief(model, b, list(actions), list(observations))
    except ZeroProbabilityHistory:
        post, _ = step_belief(model, b, list(actions), [None] * len(actions))
    return b, rho, post


def known_history(packet: msg.HistoryPacket | None) -> History:
    """A complete history packet's (action, observation) per step; None for no packet or an
    incomplete one (the period closes as if it were missing)."""
    if packet is None or not packet.complete:
        return None
    return [(e.action, e.observation) for e in packet.entries if e]


def drop_observations(histories: Sequence[History]) -> list[History]:
    """The same histories with every observation removed (actions kept)."""
    return [None if h is None else [(a, None) for a, _ in h] for h in histories]


def close_period_belief(model: RhoDecPOMDP, prior: np.ndarray,
                        policies: Sequence[LocalPolicy | None], histories: Sequence[History],
                        c: int) -> tuple[PeriodBelief, str]:
    """(b after the period, note): :func:`.joint_belief.period_belief` of ``histories`` from
    ``prior``; if the known observations are impossible under ``policies``, the same with the
    observations dropped and the note :data:`DROPPED_NOTE` (else the note is empty); where
    the missing histories are too many to sum exactly, a particle estimate and the note
    :data:`SAMPLED_NOTE`."""
    try:
        res, sampled = _period_belief(model, prior, policies, list(histories), c)
        note = ""
    except ZeroProbabilityHistory:
        blind = drop_observations(histories)
        res, sampled = _period_belief(model, prior, policies, blind, c)
        note = DROPPED_NOTE
    if sampled:
        note = f"{note}; {SAMPLED_NOTE}" if note else SAMPLED_NOTE
    return res, note


def _period_belief(model: RhoDecPOMDP, prior: np.ndarray,
                   policies: Sequence[LocalPolicy | None], histories: Sequence[History],
                   c: int) -> tuple[PeriodBelief, bool]:
    """(period belief, sampled): exact (:func:`.joint_belief.period_belief`), or — where the
    missing histories do not collapse into classes (:class:`.class_belief.PredictionTooLarge`)
    — the seeded particle estimate of :mod:`.sampled_belief` (deterministic: the replay
    recomputes it)."""
    try:
        return period_belief(model, prior, list(policies), list(histories), c), False
    except PredictionTooLarge:
        mass = sampled_mass(model, prior, list(policies), list(histories), c)
        total = float(mass.sum())
        if not total > 0.0:
            raise ZeroProbabilityHistory(
                "the known observations of the period have probability zero under the "
                "missing agents' policies (particle estimate)") from None
        missing = tuple(i for i, h in enumerate(histories) if h is None)
        return PeriodBelief(mass / total, total, missing, False), True


def rule_memory(rule: Sequence[int], n_observations: int, stage: int) -> int:
    """The fewest last observations m that the decision rule δ_j (``rule``, j = ``stage``)
    depends on: the smallest m ≤ j with rule[h] = rule[h mod |Z|^m] for every history index
    h (the oldest observation is the most significant digit). A rule that ignores the
    history has m = 0; a continuation stage of :mod:`.epoch_planning` depends only on the
    observations since its block started. The agent needs only these observations to stay
    on the policy, and the ground station only these to know what it did."""
    m = 0
    while m < stage and any(rule[h] != rule[h % n_observations**m] for h in range(len(rule))):
        m += 1
    return m


def continued_local(local: LocalPolicy, offset: int, prefix: Sequence[int | None], c: int,
                    fallback: Sequence[int]) -> LocalPolicy | None:
    """The c-stage rules an agent applied in a period it flew on an *older* policy (one that
    started ``offset`` steps before the period; issue #13, ``runtime.continue_policy``), as a
    function of its observations of the period only — what :func:`.joint_belief.period_belief`
    needs for an agent whose history of the period is missing.

    Stage j of the period is stage g = offset + j of ``local``: rule[θ_{1:j}] =
    local.rules[g][idx(prefix)·|Z|^j + idx(θ)] with ``prefix`` the agent's own observations
    of the ``offset`` steps before the period; a stage g ≥ H (the policy has run out) is the
    fallback action ``fallback[j]`` of that step. ``None`` in ``prefix`` (an observation the
    ground station does not know) is allowed only where no stage of the period depends on it
    (:func:`rule_memory`); otherwise the result is None (the rules are not known).
    """
    z = local.n_observations
    if len(prefix) != offset:
        raise ValueError(f"prefix of {len(prefix)} observations for an offset of {offset}")
    need_from = offset
    for j in range(c):
        g = offset + j
        if g < local.horizon:
            need_from = min(need_from, g - rule_memory(local.rules[g], z, g))
    if any(x is None for x in prefix[max(0, need_from):]):
        return None
    p_idx = 0
    for x in prefix:
        p_idx = p_idx * z + (0 if x is None else int(x))
    rules = []
    for j in range(c):
        g = offset + j
        if g < local.horizon:
            rules.append(np.asarray(local.rules[g][p_idx * z**j:(p_idx + 1) * z**j]))
        else:
            rules.append(np.full(z**j, int(fallback[j]), dtype=np.int64))
    return LocalPolicy(tuple(rules), z)


def assumed_local(model: RhoDecPOMDP, fallback: str, local: LocalPolicy, agent: int,
                  epoch: int, period: int, c: int, prefix: Sequence[int | None]
                  ) -> LocalPolicy | None:
    """Agent ``agent``'s (0-based) rules in ``period`` when it flew it on epoch ``epoch`` <
    ``period``'s policy ``local`` (its next policy was late; ``runtime.continue_policy``):
    :func:`continued_local` with offset (period − epoch)·c, ``prefix`` its observations of
    steps epoch·c … period·c − 1, and the mission's ``fallback`` rule where the policy has run
    out (``first_action``: the policy's first action; else the named heuristic at each step).
    The ground station uses it for an agent whose history of the period is missing and whose
    packets say it was on that epoch; ``rhodec-gcs replay`` rebuilds the same rules from the
    ``assumed`` field of the ``period`` record."""
    from rhodec_mav.planners.baselines import heuristic_actions

    start = period * c
    if fallback == "first_action":
        fb = [int(local.rules[0][0])] * c
    else:
        fb = [int(heuristic_actions(model, fallback, start + j)[agent]) for j in range(c)]
    return continued_local(local, (period - epoch) * c, prefix, c, fb)


class ContinuationMemory:
    """What the ground station remembers to know the rules of an agent that flew a period on
    an older epoch (its next policy was late; ``runtime.continue_policy``), bounded to the
    last :attr:`RECENT_PERIODS` periods: the epochs' joint policies, the epoch each agent's
    status packets name per period (an agent switches policy only at period boundaries, so
    one status says it for the whole period) and its observations of each closed period."""

    #: Periods back that are remembered.
    RECENT_PERIODS = 8

    def __init__(self, settings: RuntimeSettings) -> None:
        self.c = settings.c
        self.fallback = settings.mission.fallback
        self.enabled = bool(settings.mission.runtime.get("continue_policy", True))
        self.policies: dict[int, JointPolicy] = {}
        self.status_epoch: dict[tuple[int, int], int] = {}
        self.period_obs: dict[tuple[int, int], tuple[int | None, ...]] = {}

    def status(self, pkt: msg.StatusPacket) -> None:
        """Note the policy epoch a status packet says was in force at its step."""
        if pkt.epoch >= 0:
            self.status_epoch.setdefault((pkt.agent, pkt.step // self.c), pkt.epoch)

    def assume(self, model: RhoDecPOMDP, k: int,
               packets: dict[int, tuple[msg.HistoryPacket, int]],
               histories: Sequence[History], pols: list[LocalPolicy | None]
               ) -> dict[str, Any]:
        """Closing period k: for each agent with no complete history (``histories[i]`` None)
        whose packets — a status of the period, else its incomplete history's ``epoch`` —
        name an epoch e < k, put epoch e's continued rules (:func:`assumed_local`) into
        ``pols`` (in place). Returns {agent id: {"epoch": e, "prefix": [...]}} (the
        ``assumed`` field of the ``period`` record). Records the period's observations from
        ``packets`` (agent id → (history packet, seq)) and forgets what is too old."""
        c = self.c
        for a, (pkt, _) in packets.items():
            self.period_obs[(a, k)] = tuple(None if e is None else e.observation
                                            for e in pkt.entries)
        out: dict[str, Any] = {}
        for i in range(len(histories) if self.enabled else 0):
            a = i + 1
            if histories[i] is not None:
                continue
            got = packets.get(a)  # (a resent history names the epoch at its resending)
            e = self.status_epoch.get((a, k), got[0].epoch if got is not None else None)
            if e is None or not 0 <= e < k or e not in self.policies:
                continue
            prefix = [z for p in range(e, k) for z in self.period_obs.get((a, p), (None,) * c)]
            lp = assumed_local(model, self.fallback, self.policies[e].local[i], i, e, k, c,
                               prefix)
            if lp is not None:
                pols[i] = lp
                out[str(a)] = {"epoch": e, "prefix": prefix}
        keep = k - self.RECENT_PERIODS
        for d in (self.status_epoch, self.period_obs):
            for key in [key for key in d if key[1] < keep]:
                del d[key]
        for e in [e for e in self.policies if e < keep]:
            del self.policies[e]
        return out


def on_policy(rules: Sequence[str]) -> bool:
    """Every agent applied its planned policy at the step."""
    return all(r == "policy" for r in rules)


def off_policy(rules: Sequence[str]) -> bool:
    """Some agent used the fallback rule, missed the step or was silent."""
    return any(r in OFF_POLICY_RULES for r in rules)


def radar_counts(model: RhoDecPOMDP, actions: Sequence[Sequence[int]]) -> tuple[list[int], int]:
    """(radar uses per agent, steps with every agent on radar — interference) of per-step joint
    actions; zeros for a model without a ``radar`` action name."""
    names = model.action_names or ()
    n = model.n_agents
    radar = [sum(1 for a in actions if names and names[i][a[i]] == "radar") for i in range(n)]
    both = sum(1 for a in actions if names and all(names[i][a[i]] == "radar" for i in range(n)))
    return radar, both


@dataclass
class StepTotals:
    """Running aggregates the ground station keeps instead of the per-step history (which is
    in the mission log): closed steps, steps on the planned policy and off it (as the summary
    counts them), Σ_t γ^t ρ(b_t, a_t) over the closed steps (the monitor's reward so far; the
    total reward of the paper objective once the mission is over), solves and marginalised
    periods."""

    steps: int = 0
    policy_steps: int = 0
    fallback_steps: int = 0
    discounted_rho: float = 0.0
    solves: int = 0
    marginalised_periods: int = 0

    def add_step(self, t: int, rho: float, discount: float, rules: Sequence[str]) -> None:
        """Count step t with reward ρ(b_t, a_t) = ``rho`` and the agents' ``rules``."""
        self.steps += 1
        self.discounted_rho += discount**t * rho
        self.policy_steps += on_policy(rules)
        self.fallback_steps += off_policy(rules)
