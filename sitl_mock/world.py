"""The shared lockstep world of one mission: hidden target, sensor model, interference.

The world is a plain thread-safe Python object; the MAVLink vehicles of :mod:`sitl_mock.vehicle`
are one front end to it, and the in-process experiment simulator can drive it directly to
compare runs. Every random draw goes through :mod:`rhodec_mav.sampling` (one stream per
(seed, step, agent)), so the world reproduces the in-process simulator step for step.

Step semantics (design.md §5). The world is at step ``k`` with hidden state ``s_k``. Each MAV
``i`` (0-based agent index; MAVLink system ``i + 1``) calls :meth:`World.act` with its action
``a_k^i`` for step ``k``. The step *resolves* when every MAV has acted, or when the step
deadline (``step_timeout`` seconds after the **first** action of the step) passes; a MAV that
has not acted then counts as camera (no interference) and gets no observation. Resolution:

* joint action ``a_k`` (absent MAVs → camera), flat index last agent fastest;
* ``s_{k+1} = sampling.next_state(model, s_k, a_k, seed, k + 1)``;
* ``z_{k+1} = sampling.observations(model, s_{k+1}, a_k, seed, k + 1)`` — the observation
  every MAV gets for its action at step ``k``, drawn for the **true** joint action (two
  radars → both use the interference row).

Observations of MAVs that did not act are still drawn (so the random streams stay aligned)
but are not delivered. The ground-truth log is JSON Lines (see :meth:`World.write_header`).

Memory is bounded: the world keeps the records of the last ``record_window`` steps (for MAVs
that act late or ask again); the complete ground truth is the ground-truth file.
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from rhodec_mav import sampling
from rhodec_mav.model import RhoDecPOMDP

#: Version of the ground-truth file layout.
GROUND_TRUTH_VERSION = 1

#: Steps whose records the world (and each mock vehicle, its captures) keeps by default.
RECORD_WINDOW = 256


class WorldError(RuntimeError):
    """An action the world cannot take (wrong step, conflicting action, mission over)."""


@dataclass(frozen=True)
class StepRecord:
    """Ground truth of one resolved step ``k``.

    ``state`` is s_k, ``actions[i]`` the action MAV i was counted with (camera if it did not
    act), ``acted[i]`` whether it acted before resolution, ``joint_action`` the flat index,
    ``next_state`` s_{k+1}, ``observations[i]`` the drawn z_{k+1}^i and ``delivered[i]``
    the observation MAV i receives (``None`` if it did not act). ``reason`` is ``"all"``
    (every MAV acted) or ``"deadline"``.
    """

    step: int
    state: int
    actions: tuple[int, ...]
    acted: tuple[bool, ...]
    joint_action: int
    next_state: int
    observations: tuple[int, ...]
    delivered: tuple[int | None, ...]
    reason: str

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["kind"] = "step"
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> StepRecord:
        return cls(
            step=int(d["step"]),
            state=int(d["state"]),
            actions=tuple(int(x) for x in d["actions"]),
            acted=tuple(bool(x) for x in d["acted"]),
            joint_action=int(d["joint_action"]),
            next_state=int(d["next_state"]),
            observations=tuple(int(x) for x in d["observations"]),
            delivered=tuple(None if x is None else int(x) for x in d["delivered"]),
            reason=str(d["reason"]),
        )


@dataclass(frozen=True)
class ActResult:
    """What :meth:`World.act` tells the caller.

    ``step`` is the step the action was for; ``record`` the step's ground truth once it has
    resolved (``None`` while the world still waits for other MAVs); ``observation`` the
    observation for this MAV (``None`` until resolved, or if the MAV was counted absent);
    ``repeated`` is True when this MAV had already acted in that step (a retransmission).
    """

    step: int
    record: StepRecord | None
    observation: int | None
    repeated: bool


Listener = Callable[[StepRecord], None]


class World:
    """One mission's hidden target and sensors, advanced in lockstep.

    Parameters: ``model`` (a ρDec-POMDP whose agents are the MAVs, e.g.
    ``mav_tracking_model()``), ``n_mavs`` (must equal ``model.n_agents``; default that),
    ``seed``, ``step_timeout`` (seconds after the first action of a step at which the step
    resolves without the missing MAVs; ``None`` waits for all), ``n_steps`` (mission length;
    ``None`` unbounded), ``b0`` (initial belief to draw s_0 from; the model's by default),
    ``ground_truth`` (a path: the JSON Lines log is written there, one line per step,
    flushed), ``clock`` (monotonic seconds for the step deadline; injectable for tests;
    :class:`.SitlMission` gives it one that skips the process's own stalls), ``record_window`` (how
    many of the latest resolved steps' records are kept in memory; older steps are only in
    the ground-truth file, and acting in or waiting for them raises :class:`WorldError`).
    """

    def __init__(
        self,
        model: RhoDecPOMDP,
        n_mavs: int | None = None,
        seed: int = 0,
        *,
        step_timeout: float | None = 2.0,
        n_steps: int | None = None,
        b0: np.ndarray | None = None,
        ground_truth: str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
        record_window: int = RECORD_WINDOW,
    ) -> None:
        if n_mavs is None:
            n_mavs = model.n_agents
        if n_mavs != model.n_agents:
            raise WorldError(f"the model has {model.n_agents} agents but n_mavs = {n_mavs}")
        if step_timeout is not None and step_timeout < 0:
            raise WorldError(f"step_timeout must be ≥ 0 or None, got {step_timeout}")
        if n_steps is not None and n_steps < 0:
            raise WorldError(f"n_steps must be ≥ 0 or None, got {n_steps}")
        if record_window < 1:
            raise WorldError(f"record_window must be ≥ 1, got {record_window}")
        self.model = model
        self.n_mavs = int(n_mavs)
        self.seed = int(seed)
        self.step_timeout = step_timeout
        self.n_steps = n_steps
        self._clock = clock
        self._cond = threading.Condition()
        self._state = sampling.initial_state(model, self.seed, b0)
        self.initial_state = self._state
        self._step = 0
        self._pending: dict[int, int] = {}
        self._first_act: float | None = None
        self.record_window = int(record_window)
        self._records: deque[StepRecord] = deque(maxlen=self.record_window)
        self._listeners: list[Listener] = []
        self._file: IO[str] | None = None
        if ground_truth is not None:
            self._file = open(ground_truth, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
            self.write_header(self._file)

    # ---- inspection ----------------------------------------------------------------------
    @property
    def step(self) -> int:
        """The step the world is waiting for actions of."""
        with self._cond:
            return self._step

    @property
    def state(self) -> int:
        """The current hidden state s_step (ground truth; never sent to the agents)."""
        with self._cond:
            return self._state

    @property
    def records(self) -> list[StepRecord]:
        """Copy of the ground truth of the resolved steps still in memory (the last
        ``record_window``; every step while the mission is shorter), in order."""
        with self._cond:
            return list(self._records)

    def _record_locked(self, step: int) -> StepRecord | None:
        """The record of resolved ``step`` (caller holds the lock); None if it has not
        resolved; :class:`WorldError` if it is older than the window."""
        if step >= self._step:
            return None
        first = self._step - len(self._records)
        if step < first:
            raise WorldError(f"step {step} is older than the {self.record_window} steps the "
                             f"world keeps (it is at step {self._step}); see the ground truth")
        return self._records[step - first]

    @property
    def done(self) -> bool:
        with self._cond:
            return self.n_steps is not None and self._step >= self.n_steps

    def header(self) -> dict[str, Any]:
        """The first line of the ground-truth log."""
        return {
            "kind": "header",
            "version": GROUND_TRUTH_VERSION,
            "model": self.model.name,
            "n_mavs": self.n_mavs,
            "seed": self.seed,
            "step_timeout": self.step_timeout,
            "n_steps": self.n_steps,
            "initial_state": self.initial_state,
            "state_names": list(self.model.state_names or ()),
        }

    def write_header(self, fh: IO[str]) -> None:
        fh.write(json.dumps(self.header()) + "\n")
        fh.flush()

    def add_listener(self, listener: Listener) -> None:
        """Call ``listener(record)`` after each step resolves (outside the world's lock)."""
        with self._cond:
            self._listeners.append(listener)

    # ---- acting --------------------------------------------------------------------------
    def act(self, mav: int, action: int, step: int) -> ActResult:
        """MAV ``mav`` (0-based) takes ``action`` at ``step``.

        Idempotent: repeating the same action for a step returns the same result
        (``repeated=True``). Acting in a step that has resolved returns its record (the
        observation is ``None`` if the MAV was counted absent). Raises :class:`WorldError`
        for a future step, a different action in the same step, an unknown MAV or action, or
        a mission that is over.
        """
        if not 0 <= mav < self.n_mavs:
            raise WorldError(f"MAV index {mav} out of range 0..{self.n_mavs - 1}")
        if not 0 <= action < self.model.n_actions[mav]:
            raise WorldError(f"action {action} out of range for MAV {mav}")
        # a step whose deadline has passed resolves first — and its listeners are told (the
        # other vehicles send their detections of it) whatever this call returns or raises
        resolved: StepRecord | None = None
        late: StepRecord | None = None
        try:
            with self._cond:
                late = self._tick_locked()
                out = self._act_locked(mav, action, step)
                resolved = out.record if not out.repeated else None
            return out
        finally:
            for rec in (late, resolved):
                if rec is not None:
                    self._notify(rec)

    def _act_locked(self, mav: int, action: int, step: int) -> ActResult:
        """:meth:`act` once a step past its deadline has resolved (caller holds ``_cond``;
        a step it resolves is in the result's ``record``, not repeated)."""
        if step < self._step:
            rec = self._record_locked(step)
            assert rec is not None
            return ActResult(step, rec, rec.delivered[mav], repeated=True)
        if self.n_steps is not None and self._step >= self.n_steps:
            raise WorldError(f"the mission is over after {self.n_steps} steps (step {step})")
        if step > self._step:
            raise WorldError(
                f"MAV {mav} acted for step {step} but the world is at step {self._step}"
            )
        if mav in self._pending:
            if self._pending[mav] != action:
                raise WorldError(
                    f"MAV {mav} already took action {self._pending[mav]} at step {step}, "
                    f"now {action}"
                )
            return ActResult(step, None, None, repeated=True)
        self._pending[mav] = int(action)
        if self._first_act is None:
            self._first_act = self._clock()
        if len(self._pending) == self.n_mavs:
            rec = self._resolve_locked("all")
            return ActResult(step, rec, rec.delivered[mav], repeated=False)
        return ActResult(step, None, None, repeated=False)

    def tick(self) -> StepRecord | None:
        """Resolve the current step if its deadline has passed; returns the new record."""
        with self._cond:
            rec = self._tick_locked()
        if rec is not None:
            self._notify(rec)
        return rec

    def wait(self, step: int, timeout: float) -> StepRecord | None:
        """Block until ``step`` has resolved (deadline ticks included) or ``timeout`` passes."""
        end = time.monotonic() + timeout
        while True:
            self.tick()
            with self._cond:
                rec = self._record_locked(step)
                if rec is not None:
                    return rec
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.01))

    def result(self, step: int) -> StepRecord | None:
        """The record of ``step`` if it has resolved (:class:`WorldError` if it is older than
        the window)."""
        with self._cond:
            return self._record_locked(step)

    def deadline(self) -> float | None:
        """When the current step resolves without the missing MAVs, in ``time.monotonic``
        seconds (the world's ``clock`` may be another: a fake one, or one that skips this
        process's stalls)."""
        with self._cond:
            if self._first_act is None or self.step_timeout is None:
                return None
            return time.monotonic() + (self._first_act + self.step_timeout - self._clock())

    def run_joint(self, actions: Sequence[int]) -> StepRecord:
        """Convenience for in-process use: every MAV takes ``actions[i]`` at the current step."""
        step = self.step
        result: ActResult | None = None
        for i, a in enumerate(actions):
            result = self.act(i, int(a), step)
        assert result is not None and result.record is not None
        return result.record

    def close(self) -> None:
        """Close the ground-truth file (idempotent)."""
        with self._cond:
            fh, self._file = self._file, None
        if fh is not None:
            fh.close()

    # ---- internals -------------------------------------------------------------------------
    def _tick_locked(self) -> StepRecord | None:
        if (
            self._first_act is not None
            and self.step_timeout is not None
            and self._clock() >= self._first_act + self.step_timeout
        ):
            return self._resolve_locked("deadline")
        return None

    def _resolve_locked(self, reason: str) -> StepRecord:
        k = self._step
        acted = tuple(i in self._pending for i in range(self.n_mavs))
        actions = tuple(self._pending.get(i, 0) for i in range(self.n_mavs))  # 0 = camera
        joint = self.model.joint_action(actions)
        nxt = sampling.next_state(self.model, self._state, joint, self.seed, k + 1)
        obs = sampling.observations(self.model, nxt, joint, self.seed, k + 1)
        rec = StepRecord(
            step=k,
            state=self._state,
            actions=actions,
            acted=acted,
            joint_action=joint,
            next_state=nxt,
            observations=tuple(int(z) for z in obs),
            delivered=tuple(int(z) if a else None for z, a in zip(obs, acted, strict=True)),
            reason=reason,
        )
        self._state = nxt
        return self._commit_locked(rec)

    def _commit_locked(self, rec: StepRecord) -> StepRecord:
        """Close step ``rec.step``: keep and write its record, open the next step, wake the
        waiters (under ``_cond``)."""
        self._records.append(rec)
        self._step = rec.step + 1
        self._pending = {}
        self._first_act = None
        if self._file is not None:
            self._file.write(json.dumps(rec.to_json()) + "\n")
            self._file.flush()
        self._cond.notify_all()
        return rec

    def _notify(self, rec: StepRecord) -> None:
        with self._cond:
            listeners = list(self._listeners)
        for listener in listeners:
            listener(rec)


def read_ground_truth(path: str | Path) -> tuple[dict[str, Any], list[StepRecord]]:
    """Read a ground-truth JSON Lines file: (header, step records)."""
    header: dict[str, Any] = {}
    records: list[StepRecord] = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if not line.strip():
                continue
            d = json.loads(line)
            if d.get("kind") == "header":
                header = d
            elif d.get("kind") == "step":
                records.append(StepRecord.from_json(d))
    return header, records
