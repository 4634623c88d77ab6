"""In-process simulator of one episode under periodic communication (paper §III-B, design.md §5).

One episode of ``steps`` decisions, t = 0 … T−1 (T = ``steps``):

* s_0 ~ b0 (:func:`rhodec_mav.sampling.initial_state`); the joint belief starts at b_0 = b0.
* At every step t with t ≡ 0 (mod c) — a *communication step* — the agents share their local
  histories, so the joint history θ_t is common knowledge and the controller may act on
  b_t = τ(θ_t, b0) (for a planner: compute a new policy from b_t, histories restarting at t).
* Each agent i picks a_t^i from **its own** observations z^i since the last communication step
  (:meth:`TeamController.action` sees nothing else), giving the joint action a_t.
* The world moves: s_{t+1} ~ T[a_t, s_t, ·] (:func:`~rhodec_mav.sampling.next_state`) and
  z_{t+1} ~ O[a_t, s_{t+1}, ·] (:func:`~rhodec_mav.sampling.observations`); the belief given the
  true joint history is updated exactly, b_{t+1} = τ(b_t, a_t, z_{t+1}) (the paper's Eq. 2).
* Scored with the belief-dependent reward ρ(b_t, a_t) = Σ_s R(s, a_t) b_t(s) − α g(b_t).

The world is drawn only through ``initial_state``, ``next_state`` and ``observations`` of
:mod:`rhodec_mav.sampling`, keyed by (seed, step, agent), and the random controller only
through :func:`~rhodec_mav.sampling.action_stream`; so the same seed gives the same target path
under every controller (common random numbers; in the MAV domain T does not depend on a) and a
distributed run of the same seed reproduces an episode step for step.

Episode totals (with γ the model's discount; :meth:`SimulatedEpisode.total`):

* ``paper``:               Σ_{t<T} γ^t ρ(b_t, a_t)
* ``final``:               Σ_{t<T} γ^t Σ_s R(s, a_t) b_t(s) − α γ^T g(b_T)
* ``each_step_and_final``: ``paper`` − α γ^T g(b_T)
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rhodec_mav import sampling
from rhodec_mav.belief import update
from rhodec_mav.model import ModelError, Objective, RhoDecPOMDP, shannon_entropy
from rhodec_mav.returns import objective_total

_ENTROPY_BITS = shannon_entropy(2.0)


@dataclass(frozen=True)
class PlanRecord:
    """One policy computed at a communication step (epoch = start_step // c)."""

    epoch: int
    start_step: int
    value: float
    upper_bound: float
    solve_seconds: float
    stats: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SimulatedEpisode:
    """Everything that happened in one simulated episode of T = ``steps`` decisions.

    Arrays (n agents, S states):

    * ``states[t]``         s_t,                          shape (T+1,)
    * ``actions[t, i]``     a_t^i,                        shape (T, n)
    * ``joint_actions[t]``  flat a_t (last agent fastest), shape (T,)
    * ``observations[t, i]`` z_{t+1}^i (received after a_t), shape (T, n)
    * ``beliefs[t]``        b_t = τ(θ_t, b0) given the true joint history, shape (T+1, S)
    * ``uncertainty[t]``    g(b_t) with the model's g,    shape (T+1,)
    * ``entropy_bits[t]``   Shannon entropy of b_t in bits, shape (T+1,)
    * ``expected_reward[t]`` Σ_s R(s, a_t) b_t(s),        shape (T,)
    * ``rho[t]``            ρ(b_t, a_t),                  shape (T,)
    * ``state_reward[t]``   R(s_t, a_t) of the true state (for reference only), shape (T,)
    """

    controller: str
    seed: int
    steps: int
    alpha: float
    discount: float
    states: np.ndarray
    actions: np.ndarray
    joint_actions: np.ndarray
    observations: np.ndarray
    beliefs: np.ndarray
    uncertainty: np.ndarray
    entropy_bits: np.ndarray
    expected_reward: np.ndarray
    rho: np.ndarray
    state_reward: np.ndarray
    plans: tuple[PlanRecord, ...] = ()

    def total(self, objective: Objective | str = Objective.PAPER) -> float:
        """The episode's total reward under ``objective`` (module docstring)."""
        return objective_total(self.expected_reward[:self.steps], self.uncertainty,
                               self.alpha, self.discount, objective)


class TeamController(ABC):
    """Chooses each agent's action under periodic communication.

    ``period`` is the communication period c (None: the controller never uses shared data).
    The simulator calls :meth:`start` once, :meth:`communicate` at every step t ≡ 0 (mod c)
    with b_t given the shared joint history, and :meth:`action` for each agent with only
    that agent's observations since the last communication step.
    """

    name: str = "controller"
    period: int | None = None

    def start(self, model: RhoDecPOMDP, seed: int) -> None:  # noqa: B027 - optional hook
        """Begin an episode of ``model`` with world seed ``seed``."""

    def communicate(self, step: int, belief: np.ndarray) -> PlanRecord | None:
        """The agents have shared their histories at ``step``; b_step is ``belief``."""
        return None

    @abstractmethod
    def action(self, agent: int, step: int, own_observations: Sequence[int]) -> int:
        """Agent ``agent``'s action at ``step`` from its own observations since the last
        communication step (all its observations if the controller never communicates)."""


class PeriodicPlanner(TeamController):
    """Re-plan every c steps: at t ≡ 0 (mod c) solve the ρDec-POMDP of horizon h from b_t
    (``solve(planner, model, h, b0=b_t)``) and apply its decision rules δ_0 … δ_{c−1}, each
    agent's local history restarting at t. Requires 1 ≤ c ≤ h."""

    def __init__(
        self,
        planner_factory: Callable[[], Any],
        horizon: int,
        period: int,
        name: str | None = None,
    ) -> None:
        if not 1 <= period <= horizon:
            raise ModelError(
                f"communication period c = {period} must satisfy 1 ≤ c ≤ h = {horizon}"
            )
        self.planner_factory = planner_factory
        self.horizon = int(horizon)
        self.period = int(period)
        self.name = name or f"optimal_c{period}"
        self._model: RhoDecPOMDP | None = None
        self._policy: Any = None
        self._start_step = 0

    def start(self, model: RhoDecPOMDP, seed: int) -> None:
        self._model = model
        self._policy = None

    def communicate(self, step: int, belief: np.ndarray) -> PlanRecord:
        return self._plan(step, self.horizon, belief)

    def _plan(self, step: int, horizon: int, belief: np.ndarray,
              extra_stats: dict[str, object] | None = None) -> PlanRecord:
        """Solve the period starting at ``step`` from ``belief`` with ``horizon`` and keep its
        policy; the record's stats are the planner's plus ``extra_stats``."""
        from rhodec_mav.planners import solve

        assert self._model is not None, "start() first"
        t0 = time.perf_counter()
        solution = solve(self.planner_factory(), self._model, horizon, b0=belief)
        seconds = time.perf_counter() - t0
        self._policy = solution.policy
        self._start_step = step
        return PlanRecord(
            epoch=step // self.period,
            start_step=step,
            value=float(solution.value),
            upper_bound=float(solution.upper_bound),
            solve_seconds=seconds,
            stats={**dict(solution.stats), **(extra_stats or {})},
        )

    def action(self, agent: int, step: int, own_observations: Sequence[int]) -> int:
        assert self._policy is not None, "communicate() comes before the first action"
        if step - self._start_step >= self._policy.horizon:  # impossible while c ≤ h
            raise RuntimeError(f"policy of step {self._start_step} ran out at step {step}")
        return int(self._policy.local[agent].action(own_observations))


class ScheduleController(TeamController):
    """An open-loop policy applied by absolute step t: agent i takes ``schedule(t)[i]``.

    :func:`heuristic_controller` builds one for a heuristic of
    :mod:`rhodec_mav.planners.baselines` (cameras only, fixed roles, turn-taking), which is
    applied over the whole episode (turn-taking alternates with t) and never restarted.
    """

    def __init__(self, name: str, schedule: Callable[[int], Sequence[int]]) -> None:
        self.name = name
        self.schedule = schedule

    def action(self, agent: int, step: int, own_observations: Sequence[int]) -> int:
        return int(self.schedule(step)[agent])


class RandomTeamController(TeamController):
    """Each agent draws its action uniformly at random at every step from its own stream
    :func:`rhodec_mav.sampling.action_stream` (seed, t, i), apart from the world's streams."""

    name = "random"

    def __init__(self) -> None:
        self._seed = 0
        self._n_actions: tuple[int, ...] = ()

    def start(self, model: RhoDecPOMDP, seed: int) -> None:
        self._seed = int(seed)
        self._n_actions = model.n_actions

    def action(self, agent: int, step: int, own_observations: Sequence[int]) -> int:
        n = self._n_actions[agent]
        return sampling.draw(np.full(n, 1.0 / n), sampling.action_stream(self._seed, step, agent))


def heuristic_controller(name: str, model: RhoDecPOMDP) -> ScheduleController:
    """The heuristic policy ``name`` (:data:`rhodec_mav.planners.baselines.HEURISTIC_POLICIES`)
    applied by absolute step: a_t = ``heuristic_actions(model, name, t)``."""
    from rhodec_mav.planners.baselines import heuristic_actions

    heuristic_actions(model, name, 0)  # fail now on an unknown name or action names
    return ScheduleController(name, lambda step: heuristic_actions(model, name, step))


def simulate_episode(
    model: RhoDecPOMDP,
    controller: TeamController,
    seed: int,
    steps: int,
    b0: np.ndarray | None = None,
    world_b0: np.ndarray | None = None,
) -> SimulatedEpisode:
    """Run one episode of ``steps`` decisions of ``controller`` with world seed ``seed``.

    ``b0`` (default ``model.b0``) is the initial belief and, unless ``world_b0`` is given,
    the distribution of s_0; ``world_b0`` draws s_0 from another distribution (e.g. b0
    conditioned on a hostile target) while the belief still starts at ``b0``.
    See the module docstring for the order of events and :class:`SimulatedEpisode` for the record.
    """
    if steps < 0:
        raise ValueError(f"steps must be ≥ 0, got {steps}")
    b = np.array(model.b0 if b0 is None else b0, dtype=float)
    n = model.n_agents
    T = int(steps)
    states = np.zeros(T + 1, dtype=int)
    actions = np.zeros((T, n), dtype=int)
    joint_actions = np.zeros(T, dtype=int)
    observations = np.zeros((T, n), dtype=int)
    beliefs = np.zeros((T + 1, model.n_states))
    plans: list[PlanRecord] = []

    controller.start(model, seed)
    states[0] = sampling.initial_state(model, seed, b if world_b0 is None else world_b0)
    beliefs[0] = b
    histories: list[list[int]] = [[] for _ in range(n)]
    period = controller.period
    for t in range(T):
        if period is not None and t % period == 0:
            histories = [[] for _ in range(n)]
            record = controller.communicate(t, beliefs[t].copy())
            if record is not None:
                plans.append(record)
        acts = tuple(controller.action(i, t, tuple(histories[i])) for i in range(n))
        a = model.joint_action(acts)
        actions[t] = acts
        joint_actions[t] = a
        states[t + 1] = sampling.next_state(model, int(states[t]), a, seed, t + 1)
        zs = sampling.observations(model, int(states[t + 1]), a, seed, t + 1)
        observations[t] = zs
        for i in range(n):
            histories[i].append(zs[i])
        post, _ = update(model, beliefs[t], a, model.joint_observation(zs))
        beliefs[t + 1] = post

    uncertainty = np.asarray(model.g(beliefs), dtype=float)
    expected = model.stage_reward(beliefs[:T], joint_actions, belief_term=False)
    rho = model.stage_reward(beliefs[:T], joint_actions, belief_term=True, normalised=True)
    state_reward = model.R[states[:T], joint_actions] if T else np.zeros(0)
    return SimulatedEpisode(
        controller=controller.name,
        seed=int(seed),
        steps=T,
        alpha=model.alpha,
        discount=model.discount,
        states=states,
        actions=actions,
        joint_actions=joint_actions,
        observations=observations,
        beliefs=beliefs,
        uncertainty=uncertainty,
        entropy_bits=np.asarray(_ENTROPY_BITS(beliefs), dtype=float),
        expected_reward=np.asarray(expected, dtype=float),
        rho=np.asarray(rho, dtype=float),
        state_reward=np.asarray(state_reward, dtype=float),
        plans=tuple(plans),
    )


def episode_seed(base_seed: int, episode: int) -> int:
    """The world seed of episode ``episode`` of a run with seed ``base_seed``: a 32-bit word
    from ``SeedSequence([base_seed, episode])``, so runs with different base seeds share no
    episodes. Every result file records it, so one episode can be rerun (or run distributed)
    on its own with that seed."""
    seq = np.random.SeedSequence([int(base_seed) & 0xFFFFFFFF, int(episode)])
    return int(seq.generate_state(1)[0])
