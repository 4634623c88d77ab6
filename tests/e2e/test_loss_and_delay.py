"""Loss and delay (issue #8): seeded zenoh loss/delay in the transport layer
(:class:`FaultyTransport`, ``--zenoh-loss`` / ``--zenoh-delay`` or the mission's
``runtime.zenoh_loss`` / ``zenoh_delay``) plus MAVLink loss and delay in the SITL mock; with
10 %, 30 % and 50 % loss on both and delays up to 2 step periods the mission completes, every
step is closed once, and the replay of the log matches. The 51-step runs per loss rate with the
reward table are in ``benchmarks/soak.py --loss-table``."""

from __future__ import annotations

import re
import time

import pytest

from rhodec_mav.mission import MissionError, load_mission
from rhodec_mav.runtime.settings import runtime_settings
from rhodec_mav.runtime.transport import FaultyTransport, MemoryBus, TransportError
from tests.runtime_harness import MISSION, agent_rules, launch, lines, true_outcome

PERIOD = 0.02


def _pattern(seed: int, loss: float, n: int = 2000) -> list[bool]:
    bus = MemoryBus()
    got: list[bytes] = []
    rx = bus.transport()
    rx.subscribe("k/**", lambda k, p: got.append(p))
    tx = FaultyTransport(bus.transport(), loss=loss, seed=seed, name="x")
    for i in range(n):
        tx.put("k/a", str(i).encode())
    tx.close()
    rx.close()
    have = {int(p) for p in got}
    return [i in have for i in range(n)]


def test_faulty_transport_loss_is_seeded_and_near_its_rate():
    a, b, c = _pattern(1, 0.3), _pattern(1, 0.3), _pattern(2, 0.3)
    assert a == b and a != c
    assert abs(a.count(False) / len(a) - 0.3) < 0.05
    assert all(_pattern(1, 0.0))


def test_faulty_transport_says_what_it_injected_when_closed(caplog):
    bus = MemoryBus()
    tx = FaultyTransport(bus.transport(), loss=0.5, seed=3, name="agent-7")
    for i in range(40):
        tx.put("k/a", str(i).encode())
    with caplog.at_level("INFO", logger="rhodec_mav.runtime.transport"):
        tx.close()
    assert 0 < tx.dropped < 40 and tx.sent == 40
    assert caplog.messages == [f"injected zenoh faults (agent-7): {tx.dropped} of 40 puts and "
                               "query replies dropped, 0 puts delayed (loss 0.5, delay ≤ 0 s)"]


def test_faulty_transport_delays_reorders_and_drops_pending_on_close():
    bus = MemoryBus()
    got: list[tuple[float, bytes]] = []
    rx = bus.transport()
    rx.subscribe("k", lambda k, p: got.append((time.monotonic(), p)))
    tx = FaultyTransport(bus.transport(), delay=0.1, seed=0)
    t0 = time.monotonic()
    for i in range(50):
        tx.put("k", bytes([i]))
    end = time.monotonic() + 2.0
    while len(got) < 50 and time.monotonic() < end:
        time.sleep(0.01)
    assert len(got) == 50
    assert all(0.0 <= t - t0 <= 0.5 for t, _ in got)
    assert [p for _, p in got] != [bytes([i]) for i in range(50)]  # out of order
    for _ in range(20):
        tx.put("k", b"late")
    tx.close()  # pending ones are dropped, counted
    assert tx.dropped >= 1 and sum(1 for _, p in got if p == b"late") < 20
    with pytest.raises(TransportError):
        FaultyTransport(bus.transport(), loss=1.0)


def test_loss_settings_from_mission_and_command_line(tmp_path):
    text = (open(MISSION).read()
            + "zenoh_loss = 0.25\nzenoh_delay = 0.04\n")
    path = tmp_path / "m.toml"
    path.write_text(text)
    s = runtime_settings(load_mission(path))
    assert (s.zenoh_loss, s.zenoh_delay) == (0.25, 0.04)
    assert runtime_settings(load_mission(path), zenoh_loss=0.5).zenoh_loss == 0.5
    path.write_text(text.replace("zenoh_loss = 0.25", "zenoh_loss = 1.5"))
    with pytest.raises(MissionError, match="runtime.zenoh_loss"):
        load_mission(path)


def lossy_run(procs, tmp_path, loss: float, steps: int, delay_periods: float = 2.0):
    delay = delay_periods * PERIOD
    z = ["--zenoh-loss", str(loss), "--zenoh-delay", str(delay), "--fault-seed", "6"]
    t0 = time.monotonic()
    run = launch(procs, tmp_path, c=3, steps=steps, period=PERIOD,
                 sitl_extra=["--loss", str(loss), "--delay", str(delay / 2), "--jitter",
                             str(delay / 2), "--fault-seed", "6"],
                 agent_extra=z, gcs_extra=z, step_timeout=0.5, history_timeout=0.3,
                 policy_timeout=0.2)
    assert run.gcs is not None
    code = run.gcs.wait(150)
    for a in run.agents:
        assert a.wait(30) == 0
    wall = time.monotonic() - t0
    assert code == 0, run.gcs_out()
    summary = run.summary()
    assert summary["steps"] == steps
    truth = true_outcome(tmp_path)
    assert truth["steps"] == steps  # the world ran every step
    rep = run.replay()
    assert rep.returncode == 0 and "everything matches the log" in rep.stdout, rep.stdout
    rules = agent_rules(tmp_path, 2, steps)
    print(f"loss {loss:.0%} delay ≤ {delay_periods:g} periods, {steps} steps: wall {wall:.1f} s, "
          f"on policy {rules['policy']}, fallback {rules['fallback']}, true reward "
          f"{truth['total_reward']:.4f}, missed steps {truth['missed']}, marginalised "
          f"{len(summary['marginalised_periods'])}")
    return run, summary, truth, rules


@pytest.mark.parametrize("loss", [0.1, 0.3, 0.5])
def test_mission_completes_under_loss_and_delay(procs, tmp_path, loss):
    steps = 12
    _, summary, truth, rules = lossy_run(procs, tmp_path, loss, steps)
    assert rules["policy"] + rules["fallback"] == steps
    # the loss really happened: every process's fault layer says what it dropped (which
    # packets it hit depends on the traffic's timing; redundant puts and continuation may hide
    # it from the mission's figures)
    dropped = {f.name: _dropped(f) for f in sorted(tmp_path.glob("*.out"))}
    dropped = {k: v for k, v in dropped.items() if v is not None}
    assert {"gcs1.out", "agent1.out", "agent2.out"} <= set(dropped), dropped
    assert sum(dropped.values()) > 0, dropped


def _dropped(path) -> int | None:
    """Puts and replies dropped by the zenoh fault layer, from its INFO line (None: no line)."""
    for ln in lines(path):
        if m := re.search(r"injected zenoh faults \([\w-]+\): (\d+) of (\d+)", ln):
            return int(m.group(1))
    return None
