"""A clock for deadlines that does not run while this process is stalled.

A process waiting for a peer's packet with a deadline on the wall clock is fooled by a stall
of its own: CPU starvation, a paused VM, swapping, a debugger. While it is stopped, the peer's
packets wait unread in the socket (every thread of the process is stopped, the transport's
too); when it runs again, its first look at the clock says the deadline has passed, and it
gives up on a packet that is there. :class:`StallClock` measures time for such deadlines: a
watchdog thread ticks every ``tick`` seconds, and a gap between two ticks longer than
``limit`` is a stall; time beyond ``limit`` in such a gap is not counted. So

    now() = min(w, w_last + limit) − S

with w the wall clock, w_last the watchdog's last tick and S the time skipped in the stalls
seen so far: continuous and non-decreasing, running at the wall clock's rate while the process
runs, at most ``limit`` ahead of the last tick while it is stopped — also in the moment after
a stall, before the watchdog has run again. A deadline ``d`` taken on this clock keeps what was
left of it when the stall began. What counts as elapsed for the operator (solve times,
history-in → policy-out latency) stays on the wall clock: a stall is real delay there.

The watchdog needs the interpreter lock: a C call that holds it for longer than ``limit`` is a
stall too, rightly, since the transport's callbacks cannot deliver packets meanwhile.
Before :meth:`start` and after :meth:`stop` the clock is the wall clock minus the stalls seen.
The watchdog holds its clock only weakly: a clock nobody stops ends its thread with its owner.
"""

from __future__ import annotations

import logging
import threading
import time
import weakref
from collections.abc import Callable

log = logging.getLogger(__name__)


class StallClock:
    """Deadline time: the wall clock without this process's own stalls (module docstring).

    Parameters
    ----------
    clock:
        The wall clock, monotonic, in seconds (default :func:`time.monotonic`).
    tick:
        Seconds between the watchdog's ticks (default 0.05).
    limit:
        A gap between ticks longer than this many seconds is a stall (default 0.2; > ``tick``).
        The part of the gap beyond ``limit`` is skipped.
    name:
        Who this clock is for, in the line logged for each stall.
    warn_after:
        A stall of at least this many seconds is logged as a warning, a shorter one at debug
        level (default 1.0: a loaded machine stalls for a few tenths of a second often).
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic, *, tick: float = 0.05,
                 limit: float = 0.2, name: str = "this process", warn_after: float = 1.0
                 ) -> None:
        if not 0 < tick < limit:
            raise ValueError(f"StallClock needs 0 < tick < limit, got tick={tick}, limit={limit}")
        self.clock = clock
        self.tick = tick
        self.limit = limit
        self.name = name
        self.warn_after = warn_after
        self.stalls = 0  # stalls seen
        self.skipped = 0.0  # S: seconds not counted
        self.longest = 0.0  # the longest stall (gap between ticks), s
        self._lock = threading.Lock()
        self._last = clock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def now(self) -> float:
        """Deadline time, s (module docstring)."""
        with self._lock:
            w = self.clock()
            if self._thread is not None:
                w = min(w, self._last + self.limit)
            return w - self.skipped

    __call__ = now

    def seen(self) -> dict[str, float]:
        """The stalls so far: ``count``, ``skipped_s`` (S) and ``longest_s`` (the longest gap)."""
        with self._lock:
            return {"count": self.stalls, "skipped_s": self.skipped, "longest_s": self.longest}

    def start(self) -> StallClock:
        """Start the watchdog (idempotent); returns self."""
        with self._lock:
            if self._thread is None:
                self._stop = threading.Event()
                self._last = self.clock()
                self._thread = threading.Thread(
                    target=_watch, args=(weakref.ref(self), self._stop, self.tick),
                    name=f"stall-clock:{self.name}", daemon=True)
                self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the watchdog (idempotent): from now on the clock runs with the wall clock."""
        with self._lock:
            thread, self._thread = self._thread, None
        if thread is not None:
            self._stop.set()
            thread.join(timeout=1.0)
            self._note(self.clock())

    def _note(self, w: float) -> None:
        """A tick at wall time ``w``: a gap past ``limit`` since the last one is a stall."""
        with self._lock:
            gap = w - self._last
            self._last = w
            if gap <= self.limit:
                return
            self.stalls += 1
            self.skipped += gap - self.limit
            self.longest = max(self.longest, gap)
        log.log(logging.WARNING if gap >= self.warn_after else logging.DEBUG,
                "%s did not run for %.2f s (CPU load, a paused VM?): its deadlines do not "
                "count that time", self.name, gap)


def _watch(ref: weakref.ref[StallClock], stop: threading.Event, tick: float) -> None:
    """The watchdog: a tick every ``tick`` s until ``stop`` is set or the clock is gone."""
    while not stop.wait(tick):
        clock = ref()
        if clock is None:
            return
        clock._note(clock.clock())
        del clock
