"""Local policy trees, joint policies, exact evaluation and Monte-Carlo simulation.

A local policy of agent i for horizon h is a list of decision rules δ_t^i, t = 0..h−1, each a
map from the agent's own observation history (z_1, …, z_t) to an action (its own past actions
follow from the policy). ``rules[t]`` is an int array of length |Z_i|^t indexed by the history
index h_t with h_0 = 0 and h_{t+1} = h_t·|Z_i| + z_{t+1} (earliest observation most
significant).

Exact evaluation enumerates joint observation histories forward, carrying the joint mass
p_t[θ^1, …, θ^n, s] = P(θ_t, s_t | π, b0), so that P(θ_t) = Σ_s p_t and b_t = p_t / P(θ_t):

    V(π) = Σ_t γ^t Σ_θ [ Σ_s p_t(θ, s) R(s, π(θ)) − α·[per-step] P(θ) g(b_θ) ]
           − α·[terminal] γ^h Σ_θ P(θ) g(b_θ at t = h)

Batched over many joint policies at once (a leading policy axis), which is what the brute-force
planner uses.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rhodec_mav.belief import successor_entropy, successor_entropy_table, successor_mass
from rhodec_mav.model import RhoDecPOMDP, model_hash

if TYPE_CHECKING:  # (at run time from __getattr__ below, on first use)
    from rhodec_mav.evaluation import Evaluation, SampledEpisode

POLICY_SCHEMA_VERSION = 1


class PolicyError(ValueError):
    """A policy does not fit the model or a policy file is malformed."""


@dataclass(frozen=True, eq=False)
class LocalPolicy:
    """Agent-local decision rules: ``rules[t][h]`` = action at stage t for history index h."""

    rules: tuple[np.ndarray, ...]
    n_observations: int

    def __post_init__(self) -> None:
        rules = []
        for t, r in enumerate(self.rules):
            arr = np.asarray(r, dtype=np.int64).reshape(-1)
            if arr.size != self.n_observations**t:
                raise PolicyError(
                    f"decision rule at stage {t} has {arr.size} entries, expected "
                    f"|Z_i|^{t} = {self.n_observations**t}"
                )
            arr.setflags(write=False)
            rules.append(arr)
        object.__setattr__(self, "rules", tuple(rules))

    @property
    def horizon(self) -> int:
        return len(self.rules)

    @staticmethod
    def history_index(observations: Sequence[int], n_observations: int) -> int:
        h = 0
        for z in observations:
            h = h * n_observations + int(z)
        return h

    def action(self, observations: Sequence[int]) -> int:
        """δ_t(z_1..z_t) with t = len(observations) (< horizon)."""
        t = len(observations)
        if t >= self.horizon:
            raise PolicyError(f"policy of horizon {self.horizon} has no decision at stage {t}")
        for z in observations:
            if not 0 <= int(z) < self.n_observations:
                raise PolicyError(f"observation {z} out of range 0..{self.n_observations - 1}")
        return int(self.rules[t][self.history_index(observations, self.n_observations)])

    def truncated(self, horizon: int) -> LocalPolicy:
        return LocalPolicy(self.rules[:horizon], self.n_observations)

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, LocalPolicy)
            and self.n_observations == other.n_observations
            and len(self.rules) == len(other.rules)
            and all(np.array_equal(a, b) for a, b in zip(self.rules, other.rules, strict=True))
        )

    def __hash__(self) -> int:
        return hash((self.n_observations, tuple(r.tobytes() for r in self.rules)))


@dataclass(frozen=True, eq=False)
class JointPolicy:
    """One local policy per agent, all of the same horizon."""

    local: tuple[LocalPolicy, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "local", tuple(self.local))
        if len({p.horizon for p in self.local}) > 1:
            raise PolicyError("local policies of a joint policy must share one horizon")

    @property
    def horizon(self) -> int:
        return self.local[0].horizon if self.local else 0

    @property
    def n_agents(self) -> int:
        return len(self.local)

    def actions(self, histories: Sequence[Sequence[int]]) -> tuple[int, ...]:
        """Individual actions for each agent's own observation history."""
        if len(histories) != self.n_agents:
            raise PolicyError(f"{len(histories)} histories for {self.n_agents} agents")
        return tuple(p.action(h) for p, h in zip(self.local, histories, strict=True))

    def check_fits(self, model: RhoDecPOMDP) -> None:
        """Raise PolicyError unless agents, observation counts and actions match the model."""
        if self.n_agents != model.n_agents:
            raise PolicyError(f"policy has {self.n_agents} agents, model {model.n_agents}")
        for i, (p, na, no) in enumerate(
            zip(self.local, model.n_actions, model.n_observations, strict=True)
        ):
            if p.n_observations != no:
                raise PolicyError(
                    f"agent {i}: policy has {p.n_observations} observations, model {no}"
                )
            for t, r in enumerate(p.rules):
                if r.size and (r.min() < 0 or r.max() >= na):
                    raise PolicyError(f"agent {i} stage {t}: action out of range 0..{na - 1}")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, JointPolicy) and self.local == other.local

    def __hash__(self) -> int:
        return hash(self.local)

    # ---- serialisation -----------------------------------------------------------------
    def to_dict(
        self, model: RhoDecPOMDP | None = None, planned_for: dict[str, object] | None = None
    ) -> dict[str, object]:
        """JSON-ready dict (schema ``POLICY_SCHEMA_VERSION``).

        ``planned_for`` (see :func:`planning_record`) is stored under that key: what the
        policy was planned for, read back by :func:`read_planning_record`.
        """
        out: dict[str, object] = {
            "schema": "rhodec-mav/policy",
            "schema_version": POLICY_SCHEMA_VERSION,
            "horizon": self.horizon,
            "agents": [
                {"n_observations": p.n_observations, "rules": [r.tolist() for r in p.rules]}
                for p in self.local
            ],
        }
        if model is not None:
            out["model"] = model.name
            out["action_names"] = [list(n) for n in model.action_names or ()]
            out["observation_names"] = [list(n) for n in model.observation_names or ()]
        if planned_for is not None:
            out["planned_for"] = planned_for
        return out

    def to_json(
        self, model: RhoDecPOMDP | None = None, planned_for: dict[str, object] | None = None
    ) -> str:
        import json

        return json.dumps(self.to_dict(model, planned_for), separators=(",", ":"))

    @classmethod
    def from_dict(cls, data: object, source: str = "policy") -> JointPolicy:
        """Strict decoder: wrong schema, version or shapes raise PolicyError naming the field."""
        if not isinstance(data, dict):
            raise PolicyError(f"{source}: expected a JSON object")
        if data.get("schema") != "rhodec-mav/policy":
            raise PolicyError(f"{source}: field 'schema' must be 'rhodec-mav/policy'")
        if data.get("schema_version") != POLICY_SCHEMA_VERSION:
            raise PolicyError(
                f"{source}: field 'schema_version' is {data.get('schema_version')!r}, "
                f"this version reads {POLICY_SCHEMA_VERSION}"
            )
        agents = data.get("agents")
        if not isinstance(agents, list) or not agents:
            raise PolicyError(f"{source}: field 'agents' must be a non-empty list")
        local = []
        for i, ag in enumerate(agents):
            if not isinstance(ag, dict) or not isinstance(ag.get("n_observations"), int):
                raise PolicyError(f"{source}: agents[{i}].n_observations must be an integer")
            rules = ag.get("rules")
            if not isinstance(rules, list) or not all(
                isinstance(r, list)
                and all(isinstance(x, int) and not isinstance(x, bool) for x in r)
                for r in rules
            ):
                raise PolicyError(f"{source}: agents[{i}].rules must be a list of integer lists")
            try:
                local.append(
                    LocalPolicy(
                        tuple(np.array(r, dtype=np.int64) for r in rules), ag["n_observations"]
                    )
                )
            except PolicyError as exc:
                raise PolicyError(f"{source}: agents[{i}]: {exc}") from None
        policy = cls(tuple(local))
        if "horizon" in data and data["horizon"] != policy.horizon:
            raise PolicyError(
                f"{source}: field 'horizon' is {data['horizon']}, rules give {policy.horizon}"
            )
        return policy

    @classmethod
    def from_json(cls, text: str, source: str = "policy") -> JointPolicy:
        return cls.from_dict(_load_json(text, source), source)

    # ---- text --------------------------------------------------------------------------
    def render(self, model: RhoDecPOMDP | None = None, max_lines: int = 200) -> str:
        """Readable trees: one line per (agent, stage, own observation history)."""
        lines: list[str] = []
        for i, p in enumerate(self.local):
            anames = model.action_names[i] if model and model.action_names else None
            onames = model.observation_names[i] if model and model.observation_names else None
            lines.append(f"agent {i + 1}:")
            for t, rule in enumerate(p.rules):
                for h, a in enumerate(rule):
                    if len(lines) >= max_lines:
                        lines.append("  … (truncated)")
                        return "\n".join(lines)
                    obs = _unravel_history(h, t, p.n_observations)
                    hist = ",".join(onames[z] if onames else str(z) for z in obs) or "∅"
                    act = anames[a] if anames else str(a)
                    lines.append(f"  t={t} ({hist}) -> {act}")
        return "\n".join(lines)


#: Keys of a planning record and their JSON types.
_RECORD_FIELDS: dict[str, type | tuple[type, ...]] = {
    "model_hash": str,
    "objective": str,
    "alpha": (int, float),
    "uncertainty": str,
    "discount": (int, float),
    "horizon": int,
    "b0": list,
}


def planning_record(model: RhoDecPOMDP, horizon: int, b0: np.ndarray | None = None) -> dict:
    """What a policy was planned for, as stored in its JSON file under ``planned_for``.

    ``model_hash`` (:func:`rhodec_mav.model.model_hash`: sizes, T, O, R) identifies the model;
    ``objective``, ``alpha``, ``uncertainty`` (g's name), ``discount``, ``horizon`` and ``b0``
    (the planning belief) are the settings, which ``rhodec-gcs evaluate`` applies unless its
    options override them.
    """
    belief = model.b0 if b0 is None else np.asarray(b0, dtype=float)
    return {
        "model_hash": model_hash(model),
        "objective": model.objective.value,
        "alpha": model.alpha,
        "uncertainty": model.uncertainty.name,
        "discount": model.discount,
        "horizon": int(horizon),
        "b0": [float(x) for x in belief],
    }


#: Largest policy file read (bytes), checked before reading.
MAX_POLICY_BYTES = 256 * 1024 * 1024


def _reject_constant(name: str) -> None:
    raise ValueError(f"non-finite number {name}")


def _load_json(text: str, source: str) -> object:
    """Strict JSON: NaN / Infinity and nesting deeper than the interpreter allows refused."""
    import json

    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise PolicyError(
            f"{source}: not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from None
    except ValueError as exc:
        raise PolicyError(f"{source}: not JSON ({exc})") from None
    except RecursionError:
        raise PolicyError(f"{source}: not JSON (nested too deeply)") from None


def read_policy_file(path: str | Path) -> tuple[JointPolicy, dict]:
    """(policy, the decoded JSON object) of a policy file written by ``solve --policy-out``.

    The size is bounded (:data:`MAX_POLICY_BYTES`) before reading; non-UTF-8 text, NaN or
    ±inf, too deep nesting and every malformed field raise :class:`PolicyError`; a missing
    file raises FileNotFoundError."""
    p = Path(path)
    with open(p, "rb") as fh:
        raw = fh.read(MAX_POLICY_BYTES + 1)
    if len(raw) > MAX_POLICY_BYTES:
        raise PolicyError(f"{p}: larger than {MAX_POLICY_BYTES >> 20} MiB; not a policy file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PolicyError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    data = _load_json(text, str(p))
    policy = JointPolicy.from_dict(data, str(p))
    assert isinstance(data, dict)
    return policy, data


def read_planning_record(data: object, source: str = "policy") -> dict | None:
    """The ``planned_for`` record of a decoded policy file, validated; None when absent
    (files written before the record existed). Raises PolicyError naming a bad field."""
    if not isinstance(data, dict) or "planned_for" not in data:
        return None
    rec = data["planned_for"]
    if not isinstance(rec, dict):
        raise PolicyError(f"{source}: field 'planned_for' must be an object")
    for key, kind in _RECORD_FIELDS.items():
        value = rec.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise PolicyError(f"{source}: field 'planned_for.{key}' is missing or malformed")
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in rec["b0"]):
        raise PolicyError(f"{source}: field 'planned_for.b0' must be a list of numbers")
    if not all(math.isfinite(x) for x in [*rec["b0"], *(
            rec[k] for k in ("alpha", "discount") if isinstance(rec.get(k), int | float))]):
        raise PolicyError(f"{source}: field 'planned_for': NaN and infinity are not accepted")
    return rec


def _unravel_history(h: int, t: int, n_obs: int) -> list[int]:
    out = []
    for _ in range(t):
        h, z = divmod(h, n_obs)
        out.append(z)
    return out[::-1]


def constant_policy(model: RhoDecPOMDP, horizon: int, actions: Sequence[int]) -> JointPolicy:
    """Every agent i plays ``actions[i]`` at every history."""
    return JointPolicy(
        tuple(
            LocalPolicy(tuple(np.full(no**t, a, dtype=np.int64) for t in range(horizon)), no)
            for a, no in zip(actions, model.n_observations, strict=True)
        )
    )


def open_loop_policy(model: RhoDecPOMDP, plan: Sequence[Sequence[int]]) -> JointPolicy:
    """``plan[t][i]`` is agent i's action at stage t, whatever it observed."""
    h = len(plan)
    return JointPolicy(
        tuple(
            LocalPolicy(tuple(np.full(no**t, plan[t][i], dtype=np.int64) for t in range(h)), no)
            for i, no in enumerate(model.n_observations)
        )
    )


# ---- exact evaluation ----------------------------------------------------------------------


def _stage_rules(policies: Sequence[JointPolicy], t: int) -> list[np.ndarray]:
    """Per agent: [P, |Z_i|^t] action arrays of stage t over a batch of joint policies."""
    n = policies[0].n_agents
    return [np.stack([jp.local[i].rules[t] for jp in policies]) for i in range(n)]


def joint_action_grid(model: RhoDecPOMDP, rules: Sequence[np.ndarray]) -> np.ndarray:
    """Joint action index per (batch, θ^1, …, θ^n) from per-agent rules ``rules[i][P, H_i]``.

    Returns ``a[P, H_1, …, H_n]`` (last agent fastest).
    """
    n = len(rules)
    P = rules[0].shape[0]
    shape = [P] + [r.shape[1] for r in rules]
    out = np.zeros(shape, dtype=np.int64)
    stride = 1
    for i in range(n - 1, -1, -1):
        idx = [slice(None)] + [None] * n
        idx[i + 1] = slice(None)
        out += rules[i][tuple(idx)] * stride
        stride *= model.n_actions[i]
    return out


def propagate(model: RhoDecPOMDP, p: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """One forward step of the joint mass.

    ``p[P, H_1, …, H_n, s]`` and joint actions ``actions[P, H_1, …, H_n]`` →
    ``p'[P, H_1·Z_1, …, H_n·Z_n, s']`` with child history index h·|Z_i| + z_i.
    """
    n = model.n_agents
    lead = p.shape[:-1]
    S, Z = model.n_states, model.n_joint_observations
    flat_p = p.reshape(-1, S)
    flat_a = actions.reshape(-1)
    out = np.empty((flat_p.shape[0], Z * S))
    for a in np.unique(flat_a, return_index=True)[0]:  # (plain unique loads numpy.ma)
        rows = flat_a == a
        out[rows] = successor_mass(model, flat_p[rows], int(a))
    out = out.reshape(*lead, *model.n_observations, S)
    # [P, H1..Hn, Z1..Zn, S] -> [P, H1, Z1, ..., Hn, Zn, S]
    order = [0]
    for i in range(n):
        order += [1 + i, 1 + n + i]
    order.append(1 + 2 * n)
    out = out.transpose(order)
    new_shape = [lead[0]] + [lead[1 + i] * model.n_observations[i] for i in range(n)] + [S]
    return out.reshape(new_shape)


def uncertainty_mass(model: RhoDecPOMDP, p: np.ndarray) -> np.ndarray:
    """Σ_θ P(θ) g(b_θ) per batch row for joint mass ``p[P, …, s]`` (zero-mass histories skipped)."""
    flat = p.reshape(p.shape[0], -1, model.n_states)
    return model.uncertainty.mass_weighted(flat).sum(axis=-1)


#: Floats of joint mass one :func:`evaluate_batch` call holds at once (128 MB): the policies
#: are valued in groups, and a terminal uncertainty term in row blocks, to stay within it.
EVAL_CHUNK_FLOATS = 1 << 24
#: Floats of successor mass one block of the terminal term holds (2 MB: cache-sized blocks
#: are faster than big ones; ``benchmarks/exact_evaluation.py``).
TERMINAL_BLOCK_FLOATS = 1 << 18


def evaluate_batch(
    model: RhoDecPOMDP, policies: Sequence[JointPolicy], b0: np.ndarray | None = None
) -> list[Evaluation]:
    """Exact V(π) for each joint policy (same horizon), forward enumeration, vectorised.

    The mass ``p[P, H_1, …, H_n, s]`` is carried to stage h − 1 for at most
    ``EVAL_CHUNK_FLOATS`` floats at a time: the policies are valued in groups of that size
    (one at a time if one alone is larger), and a terminal term Σ_θ P(θ) g(b_θ) of stage h is
    summed from the stage-(h − 1) masses in row blocks (:func:`terminal_uncertainty`), never
    formed whole; for g = Shannon entropy so is every stage t ≥ 1's term Σ_θ P(θ) g(b_θ), from
    the stage-(t − 1) masses (fewer logarithms than from the formed ones). The values do not
    depend on the grouping (up to rounding).
    """
    if not policies:
        return []
    h = policies[0].horizon
    for jp in policies:
        jp.check_fits(model)
        if jp.horizon != h:
            raise PolicyError("evaluate_batch needs policies of one horizon")
    b = model.b0 if b0 is None else np.asarray(b0, dtype=float)
    per_policy = model.n_states * model.n_joint_observations ** max(0, h - 1)
    group = max(1, EVAL_CHUNK_FLOATS // per_policy)
    out: list[Evaluation] = []
    for c in range(0, len(policies), group):
        out += _evaluate_group(model, policies[c : c + group], b, h)
    return out


def _evaluate_group(
    model: RhoDecPOMDP, policies: Sequence[JointPolicy], b: np.ndarray, h: int
) -> list[Evaluation]:
    """:func:`evaluate_batch` for one group of policies (the mass of all at once)."""
    from rhodec_mav.evaluation import Evaluation

    P = len(policies)
    n = model.n_agents
    p = np.broadcast_to(b, (P,) + (1,) * n + (model.n_states,)).copy()
    reward = np.zeros(P)
    unc = np.zeros(P)
    gamma = model.discount
    obj = model.objective
    # g = entropy: each stage t ≥ 1's term from stage t − 1's masses (the identity of
    # belief.successor_entropy: |S| + |Z| logarithms a parent instead of |Z|·|S|)
    from_parents = model.uncertainty.entropy_base is not None
    for t in range(h):
        acts = joint_action_grid(model, _stage_rules(policies, t))
        Rg = model.R.T[acts]  # [P, H..., S]
        reward += gamma**t * (p * Rg).reshape(P, -1).sum(axis=1)
        if model.alpha and obj.per_step and (t == 0 or not from_parents):
            unc += gamma**t * uncertainty_mass(model, p)
        if t + 1 < h:
            if model.alpha and obj.per_step and from_parents:
                unc += gamma ** (t + 1) * terminal_uncertainty(model, p, acts)
            p = propagate(model, p, acts)
        elif model.alpha and obj.terminal:
            unc += gamma**h * terminal_uncertainty(model, p, acts)
    if h == 0 and model.alpha and obj.terminal:
        unc += uncertainty_mass(model, p)  # no step: the terminal term is g(b0)
    return [
        Evaluation(float(r - model.alpha * u), float(r), float(u), obj)
        for r, u in zip(reward, unc, strict=True)
    ]


def terminal_uncertainty(model: RhoDecPOMDP, p: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Σ_θ' P(θ') g(b_θ') over the successors θ' = θz of one stage's mass, per batch row
    (the terminal term from stage h − 1; for g = entropy every stage t ≥ 1's term, from t − 1).

    ``p[P, H_1, …, H_n, s]`` and that stage's joint actions ``actions[P, H_1, …, H_n]`` →
    ``[P]``:
    the successor masses J[z, s'] = Σ_s p(θ, s) T[a, s, s'] O[a, s', z] of
    :func:`~rhodec_mav.belief.successor_mass`, or, for g = Shannon entropy, Σ_z G(J_z) by
    the identity of :func:`~rhodec_mav.belief.successor_entropy` without forming J. The
    (row, history) pairs of all P rows are grouped by their joint action a, so that each a is
    one product per block of at most ``TERMINAL_BLOCK_FLOATS`` floats (and
    ``EVAL_CHUNK_FLOATS``) of J, or of π and η for the identity, and each pair's Σ_z G(J_z)
    is added to its row (the order of histories does not matter to the sum).
    """
    P, S, Z = p.shape[0], model.n_states, model.n_joint_observations
    flat_p = p.reshape(-1, S)  # pair k = j · (histories per row) + history
    flat_a = actions.reshape(-1)
    owner = np.arange(flat_a.size) // max(1, flat_a.size // P)
    base = model.uncertainty.entropy_base
    # floats a block holds per history: J[z, s'] formed, or π[s'] and η[z] by the identity
    width = Z * S if base is None else Z + S
    rows = max(1, min(EVAL_CHUNK_FLOATS, TERMINAL_BLOCK_FLOATS) // width)
    order = np.argsort(flat_a, kind="stable")
    cuts = np.flatnonzero(np.diff(flat_a[order])) + 1
    out = np.zeros(P)
    for seg in np.split(order, cuts):
        a = int(flat_a[seg[0]])
        if base is not None:
            table = successor_entropy_table(model, a)
        for c in range(0, seg.size, rows):
            k = seg[c : c + rows]
            if base is not None:
                g = successor_entropy(model, flat_p[k], a, table) / math.log(base)
            else:
                J = successor_mass(model, flat_p[k], a)
                g = model.uncertainty.mass_weighted(J.reshape(-1, S)).reshape(k.size, Z).sum(1)
            out += np.bincount(owner[k], weights=g, minlength=P)
    return out


def evaluate(model: RhoDecPOMDP, policy: JointPolicy, b0: np.ndarray | None = None) -> float:
    """Exact V(π) under ``model.objective`` (see module docstring)."""
    return evaluate_batch(model, [policy], b0)[0].value


# ---- Monte-Carlo simulation ----------------------------------------------------------------


def simulate(
    model: RhoDecPOMDP,
    policy: JointPolicy,
    episodes: int,
    seed: int = 0,
    b0: np.ndarray | None = None,
) -> np.ndarray:
    """Monte-Carlo returns of ``episodes`` runs: states, actions and observations are sampled;
    the belief terms use the exact joint belief b_t given the sampled joint history, so
    E[return] = V(π). Returns the array of per-episode returns."""
    return np.array([e.total for e in simulate_episodes(model, policy, episodes, seed, b0)])


def simulate_episodes(
    model: RhoDecPOMDP,
    policy: JointPolicy,
    episodes: int,
    seed: int = 0,
    b0: np.ndarray | None = None,
) -> Iterator[SampledEpisode]:
    from rhodec_mav import sampling  # local import: sampling depends on model only
    from rhodec_mav.evaluation import SampledEpisode

    policy.check_fits(model)
    b_init = model.b0 if b0 is None else np.asarray(b0, dtype=float)
    gamma, alpha, obj = model.discount, model.alpha, model.objective
    for e in range(episodes):
        ep_seed = seed * 1_000_003 + e
        s = sampling.initial_state(model, ep_seed, b_init)
        b = b_init.copy()
        hist: list[list[int]] = [[] for _ in range(model.n_agents)]
        states, acts, obs = [s], [], []
        total = 0.0
        for t in range(policy.horizon):
            ind = policy.actions(hist)
            a = model.joint_action(ind)
            total += gamma**t * float(model.R[s, a])
            if alpha and obj.per_step:
                total -= gamma**t * float(model.belief_cost(b, normalised=True))
            s = sampling.next_state(model, s, a, ep_seed, t + 1)
            z_ind = sampling.observations(model, s, a, ep_seed, t + 1)
            if model.factored:
                nb = model.transition_left(b, a) * model.observation_likelihood(a, z_ind)
            else:
                nb = b @ model.TO[a, :, model.joint_observation(z_ind), :]
            b = nb / nb.sum()
            for i, z in enumerate(z_ind):
                hist[i].append(z)
            states.append(s)
            acts.append(ind)
            obs.append(z_ind)
        if alpha and obj.terminal:
            total -= gamma**policy.horizon * float(model.belief_cost(b, normalised=True))
        yield SampledEpisode(tuple(states), tuple(acts), tuple(obs), total)


def count_local_policies(n_actions: int, n_observations: int, horizon: int) -> int:
    """|A_i|^((|Z_i|^h − 1)/(|Z_i| − 1)): number of deterministic local policies."""
    nodes = sum(n_observations**t for t in range(horizon))
    return n_actions**nodes


def __getattr__(name: str) -> object:
    """``Evaluation`` and ``SampledEpisode`` are :mod:`rhodec_mav.evaluation`'s (made on first
    use: a dataclass's methods are compiled when it is made, and a solve needs neither)."""
    if name in ("Evaluation", "SampledEpisode"):
        from rhodec_mav import evaluation

        return getattr(evaluation, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
