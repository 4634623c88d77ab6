"""The one seeded sampler shared by the in-process simulator and the SITL mock (design.md §5).

Every random draw of a mission comes from a stream keyed by (seed, step, agent), so a
distributed run reproduces the in-process run step for step whatever the message timing:

* ``stream(seed, 0, WORLD)``     draws the initial state s_0 ~ b0;
* ``stream(seed, t, WORLD)``     draws s_t ~ T[a_{t−1}, s_{t−1}, ·] (t ≥ 1);
* ``stream(seed, t, i)``         draws agent i's observation z_t^i (t ≥ 1) from
  P(z^i | s_t, a_{t−1}, z^1..z^{i−1}), the chain rule of O[a, s', ·] — exact for any O,
  and simply the marginal when the agents' observations are independent given (s', a).

Draws use ``rng.random()`` and inverse-CDF lookup, so the results depend only on the seed.

A controller that acts at random (the "random" baseline of the experiments) draws agent i's
action at step t from :func:`action_stream` ``(seed, t, i)``, a separate family of streams, so
its choices never shift the world's draws (common random numbers across policies).
"""

from __future__ import annotations

import numpy as np

from rhodec_mav.model import RhoDecPOMDP

#: The agent id of the world's own stream (target motion, initial state).
WORLD = -1


def stream(seed: int, step: int, agent: int) -> np.random.Generator:
    """The random stream of (seed, step, agent); ``agent = WORLD`` for the target."""
    return np.random.default_rng(
        np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(step), int(agent) + 1])
    )


#: Extra entropy word that separates the action streams from the world's streams. It must be
#: non-zero: SeedSequence pads short entropy with zeros, so [s, t, i] and [s, t, i, 0] coincide.
_ACTION_STREAM_TAG = 0x61637473


def action_stream(seed: int, step: int, agent: int) -> np.random.Generator:
    """The stream for agent ``agent``'s own random action at step ``step`` (random policies).

    Distinct from every :func:`stream` of the world and of the observations.
    """
    words = [int(seed) & 0xFFFFFFFF, int(step), int(agent) + 1, _ACTION_STREAM_TAG]
    return np.random.default_rng(np.random.SeedSequence(words))


def draw(probabilities: np.ndarray, rng: np.random.Generator) -> int:
    """Inverse-CDF draw of an index from a probability vector."""
    cdf = np.cumsum(probabilities)
    u = rng.random() * cdf[-1]
    return int(min(np.searchsorted(cdf, u, side="right"), len(cdf) - 1))


def initial_state(model: RhoDecPOMDP, seed: int, b0: np.ndarray | None = None) -> int:
    """s_0 ~ b0 (the model's b0 unless given)."""
    return draw(model.b0 if b0 is None else np.asarray(b0, dtype=float), stream(seed, 0, WORLD))


def next_state(model: RhoDecPOMDP, state: int, joint_action: int, seed: int, step: int) -> int:
    """s_step ~ T[a, s, ·] for the transition into step ``step`` (≥ 1)."""
    return draw(model.transition_row(joint_action, state), stream(seed, step, WORLD))


def observations(
    model: RhoDecPOMDP, next_state_: int, joint_action: int, seed: int, step: int
) -> tuple[int, ...]:
    """(z^1, …, z^n) at step ``step`` given s_step and a_{step−1}, one stream per agent."""
    if model.factored:  # independent given (s', a): each agent from its own factor
        return tuple(draw(F[joint_action, next_state_], stream(seed, step, i))
                     for i, F in enumerate(model.O_factors or ()))
    dist = model.O[joint_action, next_state_].reshape(model.n_observations)  # [z1, ..., zn]
    chosen: list[int] = []
    for i in range(model.n_agents):
        cond = dist[tuple(chosen)]
        marginal = cond.reshape(cond.shape[0], -1).sum(axis=1)
        z = draw(marginal, stream(seed, step, i))
        chosen.append(z)
    return tuple(chosen)
