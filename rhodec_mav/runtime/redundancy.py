"""Redundant puts: each packet that matters sent k times, a short interval apart (issue #13).

A zenoh put is fire-and-forget: on a lossy field link a lost history or policy packet goes out
again only when the protocol asks for it (the agent's policy query, the next period
boundary), which at 50 % loss is often too late — the ground station then plans from a belief
marginalised over the lost history, and the agent flies the period on continuation or fallback
rules. A field link sends such packets several times instead. With independent losses at rate
p, k copies all lost has probability p^k (50 %: 0.5, 0.25, 0.125 for k = 1, 2, 3); spacing the
copies an interval apart decorrelates them from a burst.

* Agent → ground station: every period's history ``runtime.history_copies`` times (default 3),
  ``history_timeout / (2 k)`` apart, so every copy is out within half the station's history
  timeout. Each copy is its own packet (a fresh sequence number, so the secure
  configuration's replay guard accepts it; the same entries, so the station counts it a
  duplicate and never lets it change what it recorded — ground_station.py ``_on_history``).
* Ground station → agent: every policy packet ``runtime.policy_copies`` times (default 2),
  ``policy_timeout / (2 k)`` apart (the same bytes; the agent ignores an epoch it has); a
  copy still pending when the next epoch's packet goes out is dropped (never a stale epoch
  after a newer one).
* The agent's policy query at a period boundary: ``runtime.policy_queries`` (default 3) times
  within ``policy_timeout`` (:func:`query_times`); 1 = the cadence before.

With every key 1 the runtime behaves as before this module. The copies after the first go out
from :class:`Repeater`'s thread, so the step loop never waits for them.
"""

from __future__ import annotations

import heapq
import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rhodec_mav.runtime.settings import RuntimeSettings
    from rhodec_mav.runtime.transport import Transport

log = logging.getLogger("rhodec_mav.runtime.redundancy")


def copy_interval(timeout: float, copies: int) -> float:
    """Seconds between two copies: ``timeout / (2 k)`` for k = ``copies`` (so the k − 1 later
    copies are out by ``timeout · (k − 1) / (2 k)`` < ``timeout / 2``).

    Parameters
    ----------
    timeout : float
        the receiver's timeout for this packet (s): history_timeout or policy_timeout.
    copies : int
        k ≥ 1, the number of copies.
    """
    return timeout / (2 * max(1, copies))


def query_times(timeout: float, queries: int) -> tuple[float, float]:
    """(first, interval): when an agent waiting ``timeout`` s for a policy first queries the
    ground station, and how often again.

    With q = ``queries``: the first query at f = min(0.2, timeout / (q + 1)), then every
    d = min(0.25, (timeout − f) / q) — q queries at f, f + d, …, timeout − d within a short
    timeout (≲ 0.25 q s), one every 0.25 s within a long one (the startup wait). q = 1 is the
    cadence before (first at min(0.2, timeout / 2), then every 0.25 s: with timeout ≤ 0.45 s
    one query).

    Parameters
    ----------
    timeout : float
        the wait (s), policy_timeout or startup_timeout.
    queries : int
        q ≥ 1.
    """
    q = max(1, queries)
    first = min(0.2, timeout / (q + 1))
    return first, min(0.25, (timeout - first) / q)


class Repeater:
    """A daemon thread that runs callables at given times (the later copies of a packet).

    :meth:`later` schedules; :meth:`close` stops the thread, dropping what is still pending
    (a copy is only ever extra). Errors of a callable (a transport going down) are logged at
    DEBUG and ignored.

    Parameters
    ----------
    name : str
        the thread's name.
    clock : Callable[[], float]
        the monotonic clock the due times are on.
    """

    def __init__(self, name: str = "repeater",
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.name = name
        self.clock = clock
        self._cond = threading.Condition()
        self._heap: list[tuple[float, int, Callable[[], None]]] = []
        self._n = 0
        self._closed = False
        self._thread: threading.Thread | None = None
        self.sent = 0

    def later(self, delay: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` ``delay`` seconds from now (on the thread)."""
        with self._cond:
            if self._closed:
                return
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name=self.name, daemon=True)
                self._thread.start()
            self._n += 1
            heapq.heappush(self._heap, (self.clock() + delay, self._n, fn))
            self._cond.notify()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._closed and (not self._heap or self._heap[0][0] > self.clock()):
                    wait = self._heap[0][0] - self.clock() if self._heap else 0.5
                    self._cond.wait(max(0.0, min(wait, 0.5)))
                if self._closed:
                    return
                _, _, fn = heapq.heappop(self._heap)
            try:
                fn()
                self.sent += 1
            except Exception as exc:  # noqa: BLE001 - a copy is extra; the transport may be down
                log.debug("%s: a repeated put failed: %s", self.name, exc)

    def close(self) -> None:
        """Stop the thread; pending copies are dropped."""
        with self._cond:
            self._closed = True
            self._heap.clear()
            self._cond.notify_all()
            thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(2.0)


def put_copies(put: Callable[[bytes], None], payloads: Sequence[bytes], interval: float,
               repeater: Repeater) -> None:
    """``put(payloads[0])`` now and ``put(payloads[i])`` i · ``interval`` s later on
    ``repeater`` (i = 1 … k − 1, k = len(payloads)).

    Parameters
    ----------
    put : Callable[[bytes], None]
        one transmission.
    payloads : Sequence[bytes]
        the k copies, in order (the same bytes, or one packet re-encoded per copy).
    interval : float
        seconds between copies.
    repeater : Repeater
        runs the later copies.
    """
    put(payloads[0])
    for i, payload in enumerate(payloads[1:], start=1):
        repeater.later(i * interval, lambda p=payload: put(p))


class PolicyPublisher:
    """The ground station's policy puts: each packet ``runtime.policy_copies`` times,
    ``policy_timeout / (2 k)`` apart (the same bytes; an agent ignores an epoch it has).

    A later copy goes out only while its packet is still the agent's newest: once a newer
    packet has been put for that agent (the next epoch), the copies still pending of the
    older one are dropped — a late copy of an epoch that is over would otherwise reach an
    agent that just (re)started, which cannot tell it from the current one (agent.py
    ``_start_policy``).

    Parameters
    ----------
    transport : Transport
        where the packets go.
    settings : RuntimeSettings
        ``keys.policy(agent)`` (the key), ``mission.runtime["policy_copies"]`` (k; absent: 1)
        and ``policy_timeout``.
    clock : Callable[[], float]
        the monotonic clock.
    """

    def __init__(self, transport: Transport, settings: RuntimeSettings,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.transport = transport
        self.keys = settings.keys
        self.copies = int(settings.mission.runtime.get("policy_copies", 1))  # type: ignore[call-overload]
        self.interval = copy_interval(settings.policy_timeout, self.copies)
        self.repeater = Repeater("gcs-policy-copies", clock)
        self._lock = threading.Lock()
        self._latest: dict[int, int] = {}  # agent → number of its newest put

    def put(self, agent: int, payload: bytes) -> None:
        """Put ``payload`` on agent ``agent``'s policy key k times (:func:`put_copies`); the
        later copies are dropped once a newer packet is put for ``agent``."""
        key = self.keys.policy(agent)
        with self._lock:
            number = self._latest[agent] = self._latest.get(agent, 0) + 1

        def put_if_newest(p: bytes) -> None:
            with self._lock:  # held across the put: no older copy overtakes a newer put
                if self._latest[agent] == number:  # else superseded by a newer policy
                    self.transport.put(key, p)

        put_copies(put_if_newest, [payload] * self.copies, self.interval, self.repeater)

    def close(self) -> None:
        """Stop the repeater (pending copies are dropped)."""
        self.repeater.close()
