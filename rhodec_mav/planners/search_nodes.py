"""The nodes of the MAA* search and their lazily produced children.

A :class:`SearchNode` is a partial joint policy φ_t = (δ_0, …, δ_{t−1}) with its joint mass
p[θ^1, …, θ^n, s] over (clustered) histories and its exact value V(φ_t). Its children
φ_{t+1} = (φ_t, δ_t) are produced one at a time in descending F by one of three streams, all
with the same interface (``peek(threshold)`` → the next child's F if it beats ``threshold``
by more than :func:`search_margin`, else None and the stream is done; ``pop()`` → (F, the
child's decision rules); ``floats()`` → memory held):

* :class:`SortedChildren`: every child scored at once and sorted (few children);
* :class:`StreamChildren`: the stage game's best-first branch and bound
  (:class:`~rhodec_mav.planners.bayesian_game.BGPolicyStream`), F = V(φ_t) + γ^t · BG value;
* :class:`UnseenChildren`: a re-scored node's children from a tighter table, less those it
  has already given (identified by :func:`rules_key`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from rhodec_mav.planners.bayesian_game import BGPolicyStream

#: Relative margin of the search: an F or a value that does not exceed the incumbent by more
#: than SEARCH_TOLERANCE·max(1, |incumbent|) cannot improve on it (prunes near-ties).
SEARCH_TOLERANCE = 1e-9


def search_margin(x: float) -> float:
    """How much an F or value must exceed ``x`` (an incumbent) to count as better:
    ``SEARCH_TOLERANCE``·max(1, |x|), 0 when x is not finite."""
    return SEARCH_TOLERANCE * max(1.0, abs(x)) if math.isfinite(x) else 0.0


class SortedChildren:
    """All children scored by one tensor contraction, sorted by F (for few children)."""

    def __init__(self, f: np.ndarray, choices: list[np.ndarray]) -> None:
        self.order = np.argsort(-f, kind="stable")
        self.f = f[self.order]
        self.choices = choices
        self.rank = 0

    def peek(self, threshold: float) -> float | None:
        if self.rank < self.f.size and self.f[self.rank] > threshold + search_margin(threshold):
            return float(self.f[self.rank])
        self.rank = self.f.size
        return None

    def pop(self) -> tuple[float, tuple[np.ndarray, ...]]:
        cid = int(self.order[self.rank])
        v = float(self.f[self.rank])
        self.rank += 1
        picks = np.unravel_index(cid, [c.shape[0] for c in self.choices])
        return v, tuple(self.choices[i][picks[i]] for i in range(len(self.choices)))

    def floats(self) -> int:
        return self.f.size * 2


class StreamChildren:
    """Children from the stage game's best-first branch and bound, in BG units."""

    def __init__(
        self,
        u: np.ndarray,
        offset: float,
        scale: float,
        stop_at: float | None = None,
        max_floats: float | None = None,
        best_value: float = -math.inf,
    ) -> None:
        self.stream = BGPolicyStream(u, stop_at, max_floats)
        self.offset, self.scale = offset, scale

    def peek(self, threshold: float) -> float | None:
        v = self.stream.peek((threshold - self.offset) / self.scale)
        return None if v is None else self.offset + self.scale * v

    def pop(self) -> tuple[float, tuple[np.ndarray, ...]]:
        v, rules = self.stream.pop()
        return self.offset + self.scale * v, rules

    def floats(self) -> int:
        return self.stream.floats()


@dataclass(eq=False)
class SearchNode:
    stage: int
    p: np.ndarray  # [C_1, ..., C_n, S] over clusters
    value: float  # V(φ_t), discounted, stages < t
    rules: tuple[tuple[np.ndarray, ...], ...]  # rules[i][t] over agent i's clusters at stage t
    maps: tuple[tuple[np.ndarray, ...], ...]  # maps[i][t-1]: (cluster_{t-1}·Z_i + z) → cluster_t
    children: SortedChildren | StreamChildren | UnseenChildren | None = None
    floats: int = field(default=0)
    #: Children taken so far; keys of their rules (on active histories) when the node may
    #: be re-scored; whether it has been.
    taken: int = 0
    seen: set[bytes] | None = None
    rescored: bool = False


def rules_key(rules: tuple[np.ndarray, ...], active: list[np.ndarray]) -> bytes:
    """A child's identity: its rules' actions at the node's histories of positive mass."""
    return b"|".join(
        np.asarray(r, dtype=np.int64)[a].tobytes() for r, a in zip(rules, active, strict=True)
    )


class UnseenChildren:
    """A re-scored node's children (from a tighter table) less those already taken."""

    def __init__(
        self,
        inner: SortedChildren | StreamChildren,
        seen: set[bytes],
        active: list[np.ndarray],
    ) -> None:
        self.inner, self.seen, self.active = inner, seen, active
        self.pending: tuple[float, tuple[np.ndarray, ...]] | None = None

    def peek(self, threshold: float) -> float | None:
        while self.pending is None:
            if self.inner.peek(threshold) is None:
                return None
            f, rules = self.inner.pop()
            if rules_key(rules, self.active) not in self.seen:
                self.pending = (f, rules)
        f = self.pending[0]
        return f if f > threshold + search_margin(threshold) else None

    def pop(self) -> tuple[float, tuple[np.ndarray, ...]]:
        assert self.pending is not None, "pop() without a successful peek()"
        item, self.pending = self.pending, None
        return item

    def floats(self) -> int:
        # the keys (all of one length) and ≈ 64 bytes of set slot and object header each
        per_key = (len(next(iter(self.seen))) + 64) // 8 if self.seen else 0
        return self.inner.floats() + per_key * len(self.seen)


def choice_table(n_actions: int, active: np.ndarray, n_hist: int) -> np.ndarray:
    """All decision rules of one agent over its histories: [R, H]; inactive histories → 0."""
    if len(active) == 0:
        return np.zeros((1, n_hist), dtype=np.int64)
    combos = np.array(list(itertools.product(range(n_actions), repeat=len(active))), dtype=np.int64)
    table = np.zeros((combos.shape[0], n_hist), dtype=np.int64)
    table[:, active] = combos
    return table
