"""The deadline clock (runtime/stall_clock.py): it skips this process's own stalls, so the
ground station does not count an agent silent, nor an agent give up on a policy, whose packet
waits unread behind the stall; a peer that really stays silent still runs into the deadline."""

from __future__ import annotations

import logging
import threading
import time

import pytest

from rhodec_mav.mission import load_mission
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.agent import Agent
from rhodec_mav.runtime.ground_station import GroundStation
from rhodec_mav.runtime.payload import Detection, DetectionTimeout, PayloadError
from rhodec_mav.runtime.settings import runtime_settings
from rhodec_mav.runtime.stall_clock import StallClock
from rhodec_mav.runtime.transport import MemoryBus
from tests.conftest import REPO
from tests.runtime.test_mission_key import Still
from tests.runtime_harness import hold_the_interpreter, wait_until

MISSION = REPO / "missions" / "two_mav_tracking.toml"


# ---- the clock -----------------------------------------------------------------------------


def test_the_clock_skips_a_gap_past_the_limit_and_is_continuous(caplog):
    caplog.set_level(logging.DEBUG, logger="rhodec_mav.runtime.stall_clock")
    wall = [100.0]
    clock = StallClock(lambda: wall[0], tick=0.05, limit=0.2, name="the fake").start()
    try:
        assert clock.now() == pytest.approx(100.0)
        wall[0] = 100.1  # within the limit: counted, whether the watchdog ticked or not
        assert clock.now() == pytest.approx(100.1)
        wait_until(lambda: clock._last == 100.1, 5.0, "a tick at 100.1")
        wall[0] = 103.1  # 3 s without a tick: only the limit counts, before and after the
        assert clock.now() == pytest.approx(100.3)  # watchdog has seen the gap
        wait_until(lambda: clock.stalls == 1, 5.0, "the 3 s gap seen")
        assert clock.now() == pytest.approx(100.3)
        assert clock.skipped == pytest.approx(2.8) and clock.longest == pytest.approx(3.0)
        wall[0] = 103.2  # and it runs on with the wall clock
        assert clock.now() == pytest.approx(100.4)
        wait_until(lambda: clock._last == 103.2, 5.0, "a tick at 103.2")
        wall[0] = 103.7  # a short stall: skipped too, logged at debug level only
        wait_until(lambda: clock.stalls == 2, 5.0, "the 0.5 s gap seen")
        assert clock.now() == pytest.approx(100.6)
    finally:
        clock.stop()
    wall[0] = 110.0  # stopped: the wall clock less what was skipped
    assert clock.now() == pytest.approx(110.0 - 2.8 - 0.3)
    # (a real stall of this process meanwhile is another clock's: the fake one did not move)
    said = [(r.levelno, r.getMessage()) for r in caplog.records
            if r.getMessage().startswith("the fake ")]
    assert said == [
        (logging.WARNING, "the fake did not run for 3.00 s (CPU load, a paused VM?): its "
                          "deadlines do not count that time"),
        (logging.DEBUG, "the fake did not run for 0.50 s (CPU load, a paused VM?): its "
                        "deadlines do not count that time")]
    with pytest.raises(ValueError, match="tick < limit"):
        StallClock(tick=0.3, limit=0.2)


def test_a_held_interpreter_is_a_stall_and_the_clock_runs_on_after_it(caplog):
    caplog.set_level(logging.DEBUG, logger="rhodec_mav.runtime.stall_clock")
    clock = StallClock(name="test").start()
    try:
        w0, d0 = time.monotonic(), clock.now()
        hold_the_interpreter(1.0)
        w1, d1 = time.monotonic(), clock.now()
        assert w1 - w0 >= 1.0
        assert 0.0 <= d1 - d0 <= 0.5  # at most the limit (0.2 s) of the stall, plus slack
        wait_until(lambda: clock.stalls >= 1, 5.0, "the stall seen")
        time.sleep(0.3)
        assert clock.now() - d1 >= 0.1  # the clock runs again
    finally:
        clock.stop()
    assert any("test did not run for" in r.getMessage() for r in caplog.records)


# ---- the ground station ----------------------------------------------------------------------


def status(s, agent: int, step: int, seq: int) -> bytes:
    return msg.encode(msg.StatusPacket(s.name, agent, seq, step, 0, 0, 0, "policy", time.time()))


def test_a_stall_of_the_station_is_not_an_agents_silence():
    """Agent 1's status of step 0 is in; the station's process stalls for 2.5× the history
    timeout (1 s: a loaded machine's slow moments, which are no stall, leave it most of its
    time); when it runs again, its timers run before agent 2's status (sent meanwhile) is
    delivered. The step must wait for it. Agent 2 silent at step 1 is still counted silent
    once the timeout has run."""
    s = runtime_settings(load_mission(MISSION), c=3, steps=30, seed=0, step_period=0.3,
                         policy_timeout=0.5, history_timeout=1.0, exact=True)
    bus = MemoryBus()
    gs = GroundStation(s, bus.transport())
    gs.start()
    peer = bus.transport()
    try:
        for i in (1, 2):
            peer.declare_token(s.keys.alive(i))
        gs.poll()
        assert gs.epoch == 0
        peer.put(s.keys.status(1), status(s, 1, 0, seq=1))
        gs.poll()
        assert 0 in gs.steps and gs.next_step == 0
        hold_the_interpreter(2.5)
        gs.poll()  # the timers, before the transport delivers what came during the stall
        assert gs.next_step == 0, "the stall was taken for agent 2's silence"
        peer.put(s.keys.status(2), status(s, 2, 0, seq=1))
        gs.poll()
        assert gs.next_step == 1
        # the watchdog's tick after the hold: an earlier small stall of a loaded host does not
        # end this wait before it (that race failed a CI run: count 1, longest 0.215 s)
        wait_until(lambda: gs.deadline_clock.seen()["longest_s"] >= 2.0, 5.0, "the stall seen")
        said = msg.decode(gs._answer_status("", b""), s.limits, "gcs_status").stalls
        assert said is not None and said["count"] >= 1 and 2.0 <= said["longest_s"]
        assert said["skipped_s"] >= 2.0  # the 2.5 s stall less the 0.2 s limit, at least
        # a silent agent is still silent: step 1 closes without agent 2, after the timeout
        peer.put(s.keys.status(1), status(s, 1, 1, seq=2))
        gs.poll()
        assert gs.next_step == 1
        wait_until(lambda: (gs.poll(), gs.next_step == 2)[1], 5.0, "step 1 closed")
        steps = [r for r in gs.log.records if r["kind"] == "step"]
        assert [r["step"] for r in steps] == [0, 1]
        assert steps[0]["used"]["2"] is not None and steps[0]["rules"] == ["policy", "policy"]
        assert steps[1]["used"]["2"] is None and steps[1]["rules"][1] == "silent"
    finally:
        gs.close()


# ---- an agent --------------------------------------------------------------------------------


def test_a_stall_of_the_agent_does_not_end_its_wait_for_a_policy():
    """An agent waits up to 1 s for epoch 1's policy; 0.1 s in, its process stalls for 2 s;
    its wait runs again, then the policy comes. It must be taken, not the wait given up; a
    policy that never comes still ends the wait after the timeout."""
    s = runtime_settings(load_mission(MISSION), c=3, steps=30, seed=0, step_period=0.3,
                         policy_timeout=1.0, history_timeout=0.5, exact=True)
    bus = MemoryBus()
    agent = Agent(s, 1, bus.transport(), Still(1), out=None)
    agent.start()
    gcs = bus.transport()
    n_o = s.model.n_observations[0]
    rules = ((0,), (0,) * n_o, (0,) * n_o**2)
    got: list[bool] = []
    waiter = threading.Thread(target=lambda: got.append(agent._wait_policy(3, 1.0)))
    try:
        waiter.start()
        time.sleep(0.1)
        hold_the_interpreter(2.0)
        time.sleep(0.1)  # the agent's wait runs before the policy is put
        gcs.put(s.keys.policy(1), msg.encode(msg.PolicyPacket(s.name, 1, 1, 1, 3, n_o, rules)))
        waiter.join(5.0)
        assert got == [True], "the agent took its own stall for a late policy"
        wait_until(lambda: agent.deadline_clock.stalls >= 1, 5.0, "the stall seen")
        t0 = time.monotonic()
        assert agent._wait_policy(6, 0.5) is False
        assert 0.5 <= time.monotonic() - t0 < 5.0
    finally:
        agent.close()


def test_a_clock_nobody_stops_ends_its_watchdog_with_its_owner():
    import gc

    clock = StallClock(name="dropped").start()
    thread = clock._thread
    assert thread is not None and thread.is_alive()
    del clock
    gc.collect()
    thread.join(2.0)
    assert not thread.is_alive()


# ---- a payload, on the agent's deadline clock -------------------------------------------------


class Listening(Still):
    """A payload whose detection comes from its receiving side (as a backend's reader thread
    puts it), waited for by the base class's ``_detect``."""

    def measure(self, action: int, step: int, deadline: float) -> Detection:
        return self._detect(step, action, deadline, send=lambda: None, resend=lambda: None)

    def deliver(self, step: int, z: int) -> None:
        with self._cond:
            self._detections[step] = Detection(self.system_id, 1, step, z, 0)
            self._cond.notify_all()


@pytest.mark.parametrize("stalled", [False, True])
def test_a_stall_of_the_agent_does_not_lose_a_detection_that_comes_after_it(stalled):
    """The agent lends the payload its deadline clock: a step with a 1 s trigger timeout, the
    process stalls for 2.5 s, the detection comes just after; it is the step's observation.
    Without the stall a detection that never comes still ends the step after its 1 s."""
    s = runtime_settings(load_mission(MISSION), c=3, steps=30, seed=0, step_period=0.3,
                         policy_timeout=1.0, history_timeout=0.5, exact=True)
    payload = Listening(1, trigger_timeout=1.0)
    agent = Agent(s, 1, MemoryBus().transport(), payload, out=None)
    assert payload.clock == agent.deadline_clock.now
    agent.deadline_clock.start()
    got: list[object] = []

    def step() -> None:
        try:
            got.append(payload.trigger(0, step=0))
        except PayloadError as exc:
            got.append(exc)

    worker = threading.Thread(target=step)
    try:
        t0 = time.monotonic()
        worker.start()
        if stalled:
            time.sleep(0.1)
            hold_the_interpreter(2.5)
            time.sleep(0.1)  # the step's wait runs before the detection comes
            payload.deliver(0, 3)
        worker.join(10.0)
        if stalled:
            assert got == [3], "the agent took its own stall for a lost detection"
        else:
            assert len(got) == 1 and isinstance(got[0], DetectionTimeout)
            assert 1.0 <= time.monotonic() - t0 < 10.0
    finally:
        agent.deadline_clock.stop()
