"""Issue #13 faults against the running system (SITL mock, ground station, two agents on
loopback), the rows of the issue's table that the unit-level tests do not start processes for:

* a mission named with 100 000 characters, or one character more than allowed: every process
  of the running system (``rhodec-gcs run`` / ``demo``, ``rhodec-agent``, ``rhodec-sitl``)
  refuses it at once with one line and exit 2 — no zenoh panic, no hang (each bounded); a
  name of the longest allowed length flies;
* ``rhodec-gcs run --log /dev/full``: the station reports the failed write in one line, plans on
  from memory, tells the agents (``log.degraded`` in its policy packets and its status
  answer), the mission finishes and the summary equals the SITL ground truth; exit 1 as
  documented (docs/field.md: a log still incomplete at the end);
* a forged and a replayed status packet of step 50 in the *secure* configuration (zenoh TLS,
  user/password, access control), put with agent 1's own zenoh credentials: rejected
  (``unauthenticated``, ``replayed``), no period closed early, every step the world's.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest

from rhodec_mav.mission import MAX_NAME_LENGTH, load_mission
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.processes import free_port, python_cmd
from tests.e2e.test_crash_recovery import closed_steps
from tests.e2e.test_field_faults import assert_recorded_as_the_world, finish
from tests.runtime_harness import MISSION, REPO, launch, lines, truth, wait_until

NAME = load_mission(MISSION).name
MODEL = load_mission(MISSION).model
RADAR = [names.index("radar") for names in MODEL.action_names]


def run_key(work: Path) -> Path:
    """Where the agents of :func:`launch` look for the mission key (``Run.key_path``)."""
    return work / "log.jsonl.key"


def _named(tmp: Path, name: str) -> str:
    text = Path(MISSION).read_text(encoding="utf-8")
    path = tmp / f"name-{len(name)}.toml"
    path.write_text(text.replace(f'name = "{NAME}"', f"name = {json.dumps(name)}", 1),
                    encoding="utf-8")
    return str(path)


# ---- a mission name too long for the key expressions ------------------------------------------


@pytest.mark.parametrize("length", [100_000, MAX_NAME_LENGTH + 1])
def test_a_too_long_mission_name_is_refused_by_every_process(tmp_path, length):
    """Every process of the running system refuses the mission at once: one line on stderr,
    exit 2, no traceback, nothing from zenoh (each process bounded by a 60 s timeout, far
    above what a refusal takes; the issue saw a zenoh panic and a hang of > 13 min)."""
    mission = _named(tmp_path, "m" * length)
    port = free_port()
    commands = {
        "run": python_cmd("rhodec_mav.cli.main", "run", "--mission", mission, "--listen",
                          f"tcp/127.0.0.1:{port}", "--log", str(tmp_path / "log.jsonl"),
                          "--timeout", "20"),
        "demo": python_cmd("rhodec_mav.cli.main", "demo", "--mission", mission, "--steps", "3",
                           "--period", "0.05"),
        "agent": python_cmd("rhodec_mav.runtime.agent", "--mission", mission, "--agent", "1",
                            "--mavlink", "udpout:127.0.0.1:9", "--connect",
                            f"tcp/127.0.0.1:{port}", "--mission-key",
                            str(tmp_path / "none.key"), "--startup-timeout", "20"),
        "sitl": python_cmd("sitl_mock", "--mission", mission, "--steps", "3"),
    }
    env = dict(os.environ, PYTHONPATH=str(REPO))
    failures = []
    for who, cmd in commands.items():
        try:
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=env,
                                 cwd=tmp_path, check=False)
        except subprocess.TimeoutExpired:
            failures.append(f"{who}: still running after 60 s")
            continue
        err = [ln for ln in res.stderr.splitlines() if ln.strip()]
        if not (res.returncode == 2 and len(err) == 1 and "Traceback" not in res.stderr
                and "panic" not in res.stderr.lower() and "mission.name" in err[0]
                and len(err[0]) < 400):
            failures.append(f"{who}: exit {res.returncode}, stderr {res.stderr[-500:]!r}")
    assert not failures, "\n".join(failures)
    assert not (tmp_path / "log.jsonl").exists()  # refused before anything was written


def test_the_longest_allowed_mission_name_flies(procs, tmp_path):
    """Control: a name of exactly the longest allowed length is a mission like any other."""
    mission = _named(tmp_path, "m" * MAX_NAME_LENGTH)
    run = launch(procs, tmp_path, c=3, steps=9, period=0.02, step_timeout=0.5,
                 mission=mission)
    finish(run, 60)
    assert run.summary()["steps"] == 9 and len(truth(tmp_path)) == 9


# ---- the mission log on a full disk -------------------------------------------------------------


def test_log_on_dev_full_plans_on_from_memory(procs, tmp_path):
    """``--log /dev/full``: every write fails with ENOSPC. The station says so in one line,
    plans on from memory, its policy packets and status answer say the log is degraded, the
    agents log that they were told; the mission finishes on planned policies, the summary it
    writes equals the SITL ground truth, and it exits 1 (the log is incomplete)."""
    # long enough (≈ 5 s) that the status query, a fresh process started at step 3, still
    # finds the station flying on a loaded machine
    steps, c = 48, 3
    stray = Path("/dev/full.gcs.log")
    stray_before = stray.exists()
    run = launch(procs, tmp_path, c=c, steps=steps, period=0.1, step_timeout=0.5,
                 gcs_extra=["--log", "/dev/full", "--mission-key", str(run_key(tmp_path))])
    assert run.gcs is not None
    wait_until(lambda: any(" step 3 " in x for x in lines(tmp_path / "agent1.out")), 60,
               "agent 1 flying")
    with open(tmp_path / "status.out", "w") as fh:
        status = procs.start("status", python_cmd(
            "rhodec_mav.cli.main", "status", "--mission", MISSION, "--connect", run.endpoint,
            "--timeout", "10"), fh)
        status.wait(30)
    code = run.gcs.wait(90)
    out = (tmp_path / "gcs1.out").read_text()
    assert code == 1, out[-3000:]
    for a in run.agents:
        assert a.wait(30) == 0
    said = [ln for ln in out.splitlines() if "mission log /dev/full" in ln]
    assert said and "No space left on device" in said[0] and "planning continues from memory" \
        in said[0], out[-3000:]
    assert "Traceback" not in out
    assert "mission log: DEGRADED" in (tmp_path / "status.out").read_text()
    for i in (1, 2):
        text = lines(tmp_path / f"agent{i}.out")
        assert any("mission log cannot be written" in x for x in text), f"agent {i} not told"
        assert sum(" policy:" in x for x in text) == steps  # planned from memory throughout
    summary = run.summary()
    world = truth(tmp_path)
    assert summary["steps"] == steps == len(world)
    assert summary["joint_actions"] == [r["joint_action"] for r in world]
    assert not summary["marginalised_periods"]
    assert stray_before or not stray.exists()  # no own log created beside the device


# ---- a forged or replayed status in the secure configuration -------------------------------------


def test_forged_and_replayed_status_with_an_agents_credentials_in_the_secure_config(
        procs, tmp_path):
    """The secure configuration (ground station a zenoh router with mTLS, user/password and
    access control; the agents its clients). A process holding agent 1's certificate and
    password — so the router lets it put on agent 1's status key — but not the mission key
    puts a status of step 50 (unsigned, and with a forged MAC), and replays a genuine status
    of this run verbatim: each rejected by its reason, no period closed by them, the mission
    finishes and every recorded step equals the world's."""
    from rhodec_mav.runtime.secure import write_demo
    from rhodec_mav.runtime.transport import ZenohTransport

    endpoint = f"tls/127.0.0.1:{free_port()}"
    paths = write_demo(NAME, 2, tmp_path / "secure", endpoint)
    steps, c = 36, 3
    run = launch(procs, tmp_path, c=c, steps=steps, period=0.1, step_timeout=0.5,
                 history_timeout=0.5, policy_timeout=0.3, start_agents=False,
                 endpoint=endpoint, gcs_extra=["--zenoh-config", str(paths["gcs"])])
    for i in (1, 2):
        run.start_agent(i, extra=["--zenoh-config", str(paths[f"agent-{i}"])])
    wait_until(lambda: closed_steps(run.log) >= 3, 60, "3 steps closed")
    recs = run.records()
    genuine = next(r for r in recs if r["kind"] == "packet" and r["accepted"]
                   and r["key"].endswith("/agent/1/status"))
    keys = msg.Keys(NAME)
    status50 = msg.StatusPacket(NAME, 1, 10_000, 50, 0, RADAR[0], 1, "policy", time.time())
    forged = json.loads(msg.encode(status50))
    forged |= {"instance": recs[0]["instance"], "incarnation": 1, "mac": "0" * 64}
    with ZenohTransport(config_file=paths["agent-1"]) as thief:
        time.sleep(0.5)
        for _ in range(5):
            thief.put(keys.status(1), msg.encode(status50))           # no MAC at all
            thief.put(keys.status(1), json.dumps(forged).encode())    # a MAC without the key
            thief.put(genuine["key"], genuine["packet"].encode())     # replayed verbatim
            time.sleep(0.1)
        time.sleep(0.3)
    at_put = closed_steps(run.log)
    assert at_put < steps - 1  # the forgeries came while the mission still flew
    finish(run)
    summary = assert_recorded_as_the_world(run, steps, c)
    rejected = summary["rejected"]
    assert rejected.get("unauthenticated", 0) >= 10 and rejected.get("replayed", 0) >= 5, \
        rejected
    # the periods were closed with the agents' own histories (none marginalised)
    assert all(not r["missing"] for r in run.records() if r["kind"] == "period")
