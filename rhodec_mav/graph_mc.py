"""Per-agent policy graphs and their batched Monte-Carlo evaluation with common random numbers.

**Policy graph.** Agent i's local policy for horizon h is a layered graph: at stage t it has
W_t^i nodes, node q plays ``actions[t][q]`` and, having observed z_{t+1}^i, moves to node
``edges[t][q, z]`` of stage t+1 (t < h−1); every agent starts at node 0 of stage 0. A local
policy tree (:class:`~rhodec_mav.policy.LocalPolicy`) is the graph whose stage-t nodes are the
histories (W_t = |Z_i|^t); :meth:`LocalGraph.from_local` merges identical subtrees bottom-up
(an open-loop policy becomes one node per stage), :meth:`LocalGraph.to_local` unrolls a graph
into the equal tree: the node of history index h_{t+1} = h_t·|Z_i| + z is
``edges[t][node(h_t), z]``.

**Batched Monte Carlo** (:class:`EpisodeSampler`). N episodes at once (numpy arrays over the
episode axis), every random draw an inverse-CDF lookup of a uniform fixed in advance —
u_0[e] for s_0 ~ b0, u_T[e, t] for s_{t+1} ~ T[a_t, s_t, ·] and u_O[e, t, i] for agent i's
z_{t+1}^i ~ O_i[a_t, s_{t+1}, ·] (a factored model; a joint O is sampled with u_O[e, t, 0]
as one joint index) — so two policies run on the same uniforms (common random numbers) and
their paired difference has a small variance. Along each episode the exact joint belief is
filtered, b_{t+1} ∝ (b_t T[a_t]) ⊙ Π_i O_i[a_t, ·, z_{t+1}^i], and the return is

    G = Σ_{t<h} γ^t [ R(s_t, a_t) − α·[per-step] g(b_t) ] − α·[terminal] γ^h g(b_h),

so E[G] = V(π) (as :func:`~rhodec_mav.policy.simulate`, whose per-(seed, step, agent)
streams reproduce a distributed run; this sampler draws its own uniforms from one seed and is
not meant to reproduce those streams). :meth:`EpisodeSampler.rollout` runs a subset of the
episodes from a recorded stage t0 on, e.g. with one agent's action at t0 and its node at
t0+1 changed — the policy-graph planner's sampled backups (:meth:`EpisodeSampler.step` runs
one stage with one agent's action overridden).
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.policy import JointPolicy, LocalPolicy
from rhodec_mav.sparse import SparseTransitions

#: Largest |A|·|S|·|S| (or |A|·|S|·|Z|) for which cumulative tables are kept for sampling.
TABLE_ENTRIES = 1 << 22
#: The sampling tables per model (a model is immutable; its tables are built once).
_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@dataclass
class LocalGraph:
    """Agent-local policy graph: ``actions[t][q]``, ``edges[t][q, z]`` (module docstring).

    Parameters
    ----------
    actions
        h int arrays, ``actions[t]`` of length W_t (W_0 = 1).
    edges
        h−1 int arrays, ``edges[t]`` of shape [W_t, |Z_i|] with values in 0..W_{t+1}−1.
    n_observations
        |Z_i|.
    """

    actions: list[np.ndarray]
    edges: list[np.ndarray]
    n_observations: int

    @property
    def horizon(self) -> int:
        return len(self.actions)

    @property
    def widths(self) -> tuple[int, ...]:
        return tuple(len(a) for a in self.actions)

    def copy(self) -> LocalGraph:
        return LocalGraph([a.copy() for a in self.actions], [e.copy() for e in self.edges],
                          self.n_observations)

    def to_local(self) -> LocalPolicy:
        """The equal policy tree (rules[t][h] = actions[t][node(h)])."""
        node = np.zeros(1, dtype=np.int64)
        rules = [self.actions[0][node]]
        for t in range(1, self.horizon):
            node = self.edges[t - 1][node].reshape(-1)
            rules.append(self.actions[t][node])
        return LocalPolicy(tuple(rules), self.n_observations)

    @classmethod
    def from_local(cls, policy: LocalPolicy) -> LocalGraph:
        """The policy tree with identical subtrees merged (bottom-up, by (action, children))."""
        h, Z = policy.horizon, policy.n_observations
        if all(np.all(r == r.flat[0]) for r in policy.rules):  # open loop: a node per stage
            return cls([np.array([int(r.flat[0])], np.int64) for r in policy.rules],
                       [np.zeros((1, Z), np.int64) for _ in range(h - 1)], Z)
        ids = None  # node id of each history of stage t+1
        actions: list[np.ndarray] = [np.empty(0, np.int64)] * h
        edges: list[np.ndarray] = [np.empty((0, Z), np.int64)] * max(0, h - 1)
        for t in range(h - 1, -1, -1):
            rule = policy.rules[t].reshape(-1, 1)
            key = rule if ids is None else np.hstack([rule, ids.reshape(-1, Z)])
            uniq, inverse = np.unique(key, axis=0, return_inverse=True)
            actions[t] = uniq[:, 0].astype(np.int64)
            if ids is not None:
                edges[t] = uniq[:, 1:].astype(np.int64)
            ids = inverse.reshape(-1)
        return cls(actions, edges, Z)


def graph_of(policy: JointPolicy) -> list[LocalGraph]:
    """Every agent's merged policy graph (:meth:`LocalGraph.from_local`)."""
    return [LocalGraph.from_local(p) for p in policy.local]


def policy_of(graphs: Sequence[LocalGraph]) -> JointPolicy:
    """The joint policy (trees) of per-agent graphs."""
    return JointPolicy(tuple(g.to_local() for g in graphs))


def _draw(cdf: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Inverse-CDF draws: row k of ``cdf[M, K]`` (cumulative, unnormalised) with u[k] ∈ [0, 1)."""
    x = u * cdf[:, -1]
    return np.minimum(np.count_nonzero(cdf <= x[:, None], axis=1), cdf.shape[1] - 1)


#: Per model with a CSR T and no dense table: its rows' cumulative sums (:func:`_csr_cumulative`).
_ROWS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _csr_cumulative(sp: SparseTransitions) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(cum[r, k], cols[r, k]): row r = a·|S| + s of a CSR T as its stored entries, padded to
    the longest row L — cum the running sums (sequential, as ``np.cumsum`` of the dense row:
    the zeros between entries add nothing), cols their s' (pad: |S| − 1). ``_draw`` on cum then
    gives entry k, and s' = cols[r, k], the same draw as on the dense row's cumulative sums
    (k past the row: |S| − 1, as there). (None, None) past ``TABLE_ENTRIES`` padded cells.
    """
    A, S, _ = sp.shape
    counts = np.diff(sp.indptr)
    L = int(counts.max()) if counts.size else 0
    if A * S * L > TABLE_ENTRIES or L == 0:
        return None, None
    rows = np.repeat(np.arange(A * S), counts)
    pos = np.arange(sp.nnz) - np.repeat(sp.indptr[:-1], counts)
    vals = np.zeros((A * S, L))
    vals[rows, pos] = sp.data
    cols = np.full((A * S, L), S - 1, dtype=np.int64)
    cols[rows, pos] = sp.indices
    np.cumsum(vals, axis=1, out=vals)
    return vals, cols


@dataclass
class Trajectory:
    """The recorded base run: per stage t (0..h−1) states ``s[t]`` [N], beliefs ``b[t]``
    [N, S], nodes ``nodes[t]`` [N, n] and the return so far ``prefix[t]`` [N]; ``total``
    [N] the returns."""

    s: list[np.ndarray]
    b: list[np.ndarray]
    nodes: list[np.ndarray]
    prefix: list[np.ndarray]
    total: np.ndarray


class EpisodeSampler:
    """N seeded episodes with fixed uniforms, run for any policy graph (module docstring).

    Parameters
    ----------
    model : the ρDec-POMDP (factored or joint O, dense or sparse T)
    horizon : h
    episodes : N
    seed : seed of the uniforms (``np.random.default_rng(seed)``)
    b0 : initial belief (the model's by default)
    """

    def __init__(self, model: RhoDecPOMDP, horizon: int, episodes: int, seed: int = 0,
                 b0: np.ndarray | None = None) -> None:
        self.model, self.horizon, self.episodes = model, int(horizon), int(episodes)
        self.b0 = np.asarray(model.b0 if b0 is None else b0, dtype=float)
        n = model.n_agents
        rng = np.random.default_rng(seed)
        self.u0 = rng.random(self.episodes)
        self.uT = rng.random((self.episodes, self.horizon))
        self.uO = rng.random((self.episodes, self.horizon, n))
        self.strides = np.array([int(np.prod(model.n_actions[i + 1:])) for i in range(n)])
        obj = model.objective
        self.per_step = bool(model.alpha) and obj.per_step
        self.terminal = bool(model.alpha) and obj.terminal
        cached = _TABLES.get(model)
        if cached is None:
            cached = _TABLES[model] = self._tables(model)
        self.T, self.cumT, self.cumO, self.lik = cached
        self.rowT = _ROWS.get(model) if self.cumT is None else None
        if self.cumT is None and self.rowT is None and model.T_sparse is not None:
            self.rowT = _ROWS[model] = _csr_cumulative(model.T_sparse)
        self.n_z = [int(z) for z in model.n_observations]

    @staticmethod
    def _tables(model: RhoDecPOMDP) -> tuple:
        """(T, cumT, cumO, lik) of ``model`` (computed once per model, ``_TABLES``)."""
        S, A = model.n_states, model.n_joint_actions
        # tables flattened over their first two axes: one integer index per row gathers
        # faster than two (row a·|S| + s of cumT, a·|S| + s' of cumO, a·|Z_i| + z of lik)
        T = cumT = None
        if A * S * S <= TABLE_ENTRIES:
            # dense; from a sparse T without caching it on the model (model.T would, and
            # that changes which path the model's batched predictions take)
            sp = model.T_sparse
            T = sp.dense() if sp is not None else np.asarray(model.T)
            cumT = np.cumsum(T, axis=2).reshape(A * S, S)  # [a·S + s, s']
        if model.factored:
            fs = model.O_factors or ()
            cumO = [np.cumsum(f, axis=2).reshape(A * S, -1) for f in fs]  # [a·S + s', z_i]
            lik = [f.reshape(A * f.shape[1], S) for f in model.factors_zt]  # [a·Z_i + z, s']
        else:
            O = model.O  # noqa: E741
            cumO = ([np.cumsum(O, axis=2).reshape(A * S, -1)] if O.size <= TABLE_ENTRIES
                    else None)
            Z = O.shape[2]
            lik = [np.ascontiguousarray(np.swapaxes(O, 1, 2)).reshape(A * Z, S)]
        return T, cumT, cumO, lik

    # ---- one step -------------------------------------------------------------------------
    def _predict(self, b: np.ndarray, a: np.ndarray) -> np.ndarray:
        """P[k, s'] = Σ_s b[k, s] T[a_k, s, s'], grouped by joint action."""
        out = np.empty_like(b)
        T = self.T
        order = np.argsort(a, kind="stable")
        sa = a[order]
        cuts = np.flatnonzero(np.diff(sa)) + 1
        for rows in np.split(order, cuts):
            if rows.size:
                ak = int(a[rows[0]])
                out[rows] = b[rows] @ T[ak] if T is not None else \
                    self.model.transition_left(b[rows], ak)
        return out

    def _next_state(self, s: np.ndarray, a: np.ndarray, u: np.ndarray) -> np.ndarray:
        if self.cumT is not None:
            return _draw(self.cumT[a * self.model.n_states + s], u)
        if self.rowT is not None and self.rowT[0] is not None:  # the CSR rows: [M, L]
            cum, cols = self.rowT
            r = a * self.model.n_states + s
            k = _draw(cum[r], u)
            return np.where(k < cols.shape[1], cols[r, np.minimum(k, cols.shape[1] - 1)],
                            self.model.n_states - 1)
        onehot = np.zeros((len(s), self.model.n_states))
        onehot[np.arange(len(s)), s] = 1.0
        return _draw(np.cumsum(self._predict(onehot, a), axis=1), u)

    def _observe(self, s2: np.ndarray, a: np.ndarray, u: np.ndarray) -> list[np.ndarray]:
        """Each agent's z_{t+1}^i [M] (u[M, n])."""
        m = self.model
        row = a * m.n_states + s2
        if m.factored:
            assert self.cumO is not None
            return [_draw(c[row], u[:, i]) for i, c in enumerate(self.cumO)]
        if self.cumO is not None:
            cdf = self.cumO[0][row]
        else:
            cdf = np.cumsum(m.O[a, s2], axis=1)
        z = _draw(cdf, u[:, 0])
        return [np.asarray(x) for x in np.unravel_index(z, m.n_observations)]

    def _likelihood(self, a: np.ndarray, z: Sequence[np.ndarray]) -> np.ndarray:
        m = self.model
        if m.factored:
            out = self.lik[0][a * self.n_z[0] + z[0]]
            for F, nz, zi in zip(self.lik[1:], self.n_z[1:], z[1:], strict=True):
                out *= F[a * nz + zi]
            return out
        joint = np.ravel_multi_index(tuple(z), m.n_observations)
        return self.lik[0][a * m.n_joint_observations + joint]

    def _cost(self, b: np.ndarray) -> np.ndarray:
        return self.model.belief_cost(b, normalised=True)

    # ---- runs -----------------------------------------------------------------------------
    def run(self, graphs: Sequence[LocalGraph], record: bool = False,
            rows: np.ndarray | None = None) -> np.ndarray | Trajectory:
        """The N returns of the joint graph (a :class:`Trajectory` with ``record``); with
        ``rows`` (episode indices) the returns of those episodes only, the same numbers as
        the full run's entries (their uniforms are the same): a run cut into pieces."""
        n = self.model.n_agents
        ep = np.arange(self.episodes) if rows is None else np.asarray(rows, dtype=np.int64)
        N = len(ep)
        cdf0 = np.broadcast_to(np.cumsum(self.b0), (N, len(self.b0)))
        s = _draw(cdf0, self.u0[ep])
        b = np.broadcast_to(self.b0, (N, len(self.b0))).copy()
        nodes = np.zeros((N, n), dtype=np.int64)
        if not record:
            return self.rollout(graphs, 0, ep, s, b, nodes)
        traj = Trajectory([], [], [], [], np.zeros(N))
        traj.total = self.rollout(graphs, 0, ep, s, b, nodes, record=traj)
        return traj

    def step(
        self, graphs: Sequence[LocalGraph], t: int, ep: np.ndarray, s: np.ndarray,
        b: np.ndarray, nodes: np.ndarray, agent: int | None = None,
        action: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, list[np.ndarray] | None]:
        """Stage t of the rows ``ep`` (module docstring): γ^t (R(s_t, a_t) − α[per-step]
        g(b_t)) [M] and, unless t is the last stage of a non-terminal objective, s_{t+1},
        b_{t+1} and every agent's z_{t+1}^i. With ``agent``, that agent plays
        ``action[M]``."""
        m, h, gamma = self.model, self.horizon, self.model.discount
        n = m.n_agents
        a = np.zeros(len(ep), dtype=np.int64)
        for i in range(n):
            act = graphs[i].actions[t][nodes[:, i]] if i != agent else action
            a += act * self.strides[i]
        reward = gamma**t * m.R[s, a]
        if self.per_step:
            reward = reward - gamma**t * self._cost(b)
        if t + 1 >= h and not self.terminal:
            return reward, None, None, None
        P = self._predict(b, a)
        s2 = self._next_state(s, a, self.uT[ep, t])
        z = self._observe(s2, a, self.uO[ep, t])
        nb = P * self._likelihood(a, z)
        return reward, s2, nb / nb.sum(axis=1, keepdims=True), z

    @staticmethod
    def advance(graphs: Sequence[LocalGraph], t: int, nodes: np.ndarray,
                z: Sequence[np.ndarray]) -> np.ndarray:
        """Every agent's node at t+1 (``nodes[M, n]`` at t, observations z_{t+1}^i)."""
        new = np.empty_like(nodes)
        for i, g in enumerate(graphs):
            new[:, i] = g.edges[t][nodes[:, i], z[i]]
        return new

    def rollout(
        self, graphs: Sequence[LocalGraph], t0: int, ep: np.ndarray, s: np.ndarray,
        b: np.ndarray, nodes: np.ndarray, record: Trajectory | None = None,
    ) -> np.ndarray:
        """Returns from stage t0 on, Σ_{t ≥ t0} γ^t (…) (+ the terminal term), of the rows
        ``ep`` (episode indices: their uniforms) at states ``s``, beliefs ``b`` and nodes
        ``nodes[M, n]`` of stage t0 (t0 = h: the terminal term alone)."""
        h = self.horizon
        total = np.zeros(len(ep))
        for t in range(t0, h):
            if record is not None:
                record.s.append(s)
                record.b.append(b)
                record.nodes.append(nodes)
                record.prefix.append(total.copy())
            r, s2, b2, z = self.step(graphs, t, ep, s, b, nodes)
            total += r
            if s2 is None:
                break
            assert b2 is not None and z is not None
            s, b = s2, b2
            if t + 1 < h:
                nodes = self.advance(graphs, t, nodes, z)
        if self.terminal:
            total -= self.model.discount**h * self._cost(b)
        return total


def run_until(
    sampler: EpisodeSampler, graph_sets: Sequence[Sequence[LocalGraph]],
    stop_at: float | None, chunk: int = 250,
) -> list[np.ndarray]:
    """The returns of every joint graph of ``graph_sets`` on the sampler's episodes, run
    chunk by chunk (all graphs on a chunk, then the next) until every episode is done or
    ``time.perf_counter()`` passes ``stop_at`` after the first chunk: the first k episodes of
    the same sample for every graph (paired), so the estimator is the same with fewer
    samples (``len`` of the arrays says how many)."""
    out: list[list[np.ndarray]] = [[] for _ in graph_sets]
    for c in range(0, sampler.episodes, max(2, chunk)):
        if c and stop_at is not None and time.perf_counter() > stop_at:
            break
        rows = np.arange(c, min(sampler.episodes, c + max(2, chunk)))
        for k, g in enumerate(graph_sets):
            r = sampler.run(g, rows=rows)
            assert isinstance(r, np.ndarray)
            out[k].append(r)
    return [np.concatenate(x) for x in out]


def simulate_batch(model: RhoDecPOMDP, policy: JointPolicy, episodes: int, seed: int = 0,
                   b0: np.ndarray | None = None) -> np.ndarray:
    """Monte-Carlo returns of ``episodes`` runs of ``policy`` by :class:`EpisodeSampler`
    (E[return] = V(π); the same numbers for the same seed, whatever the policy's form)."""
    policy.check_fits(model)
    sampler = EpisodeSampler(model, policy.horizon, episodes, seed, b0)
    out = sampler.run(graph_of(policy))
    assert isinstance(out, np.ndarray)
    return out
