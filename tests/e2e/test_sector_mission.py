"""The sector-tracking mission end to end (issue #7) as real processes on loopback: the SITL mock
(target + gimbal sensors over MAVLink), one agent per observer and the ground station (KF,
per-planning-step re-mapping), exact solves. The ground station is killed with SIGKILL in the
middle of epoch 2 (no policy in flight: both agents are past its start) and restarted from its
mission log; the agents wait for it at the next boundary. Every process is stopped by its
PID. Plus: a mission-file mistake the running system cannot run is one line naming the key."""

from __future__ import annotations

import os
import signal
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rhodec_mav.domains.sector_tracking import Estimate, sector_tracking_model
from rhodec_mav.experiments.sectors import run_seed
from rhodec_mav.mission import MissionError, load_mission, parse_mission
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.sector_payload import as_float32
from rhodec_mav.runtime.sector_planning import SectorModelProvider, fan_yaws, mission_params
from rhodec_mav.runtime.settings import runtime_settings
from tests.conftest import REPO
from tests.runtime_harness import launch, lines, truth, wait_until

SECTOR = str(REPO / "missions" / "sector_tracking.toml")
STEPS, C = 15, 3


def acted(work, step: int) -> bool:
    """Both agents have logged ``step`` (their policy of its epoch is in hand)."""
    return all(any(f" step {step} epoch " in x for x in lines(work / f"agent{i}.out"))
               for i in (1, 2))


def test_sector_mission_points_gimbals_remaps_the_model_resumes_and_replays(procs, tmp_path):
    # a long policy timeout: the agents wait for the restarted ground station's policy
    run = launch(procs, tmp_path, c=C, steps=STEPS, period=0.1, mission=SECTOR,
                 policy_timeout=20.0, timeout=120)
    wait_until(lambda: acted(tmp_path, 7), 60, "both agents at step 7")
    assert run.gcs is not None
    os.kill(run.gcs.pid, signal.SIGKILL)  # the KF lives only in this process and its log
    run.gcs.wait(5)
    run.start_gcs()
    assert run.gcs.wait(120) == 0, run.gcs_out()
    for a in run.agents:
        assert a.wait(30) == 0
    recs = run.records()
    summary = run.summary()
    restarts = [r for r in recs if r["kind"] == "restart"]
    assert len(restarts) == 1 and restarts[0]["next_period"] in (2, 3)
    periods = {r["period"]: r for r in recs if r["kind"] == "period"}
    policies = {r["epoch"]: r for r in recs if r["kind"] == "policy"}
    assert sorted(periods) == [0, 1, 2, 3] and sorted(policies) == [0, 1, 2, 3, 4]
    # the restarted process closed a period with the KF it rebuilt from the log
    assert periods[3]["seq"] > restarts[0]["seq"]
    assert summary["policy_steps"] == STEPS  # every step on its epoch's policy

    # -- the ground station re-mapped the model per planning step, centred at its KF mean
    params = mission_params(load_mission(SECTOR))
    anchors = {0: list(params.target_start)}
    for k, r in periods.items():
        st = r["model_state"]
        assert st["grid_centre"] == pytest.approx(st["mean"][:2], abs=1e-12)
        assert st["anchor"] == st["mean"][:2]
        anchors[k + 1] = st["anchor"]
        sm = sector_tracking_model(params, Estimate(np.array(st["mean"]), np.array(st["cov"])),
                                   st["anchor"])
        assert np.array_equal(sm.model.b0, np.asarray(r["plan_belief"]))
        assert np.array_equal(np.asarray(policies[k + 1]["belief"]), sm.model.b0)
        assert st["yaw_deg"] == [list(y) for y in fan_yaws(params, st["anchor"])]
    centres = [tuple(np.round(a, 9)) for a in anchors.values()]
    assert len(set(centres)) == len(centres)  # the grid moved with the KF every time

    # -- the same run as the in-process experiment (same target, draws, KF and planner); both
    # observe "detected in the sector" before the gate (issue #14; the whole-run equality to
    # 1e-9 is tests/e2e/test_sector_equivalence.py) — here at least up to the first gated-out
    # detection, across the restart
    fed = [f for k in sorted(periods) for f in periods[k]["model_state"]["fed"]]
    means = [m for k in sorted(periods) for m in periods[k]["model_state"]["step_means"]]
    gated_out = [t for t, f in enumerate(fed)
                 if any(summary["observations"][t][i] == 1 and i + 1 not in f for i in (0, 1))]
    upto = min(gated_out, default=len(fed) - 1)
    assert upto >= 2 * C + 2, "the compared prefix must span the restart (period 2)"
    ep = run_seed(replace(params, steps=STEPS), 0, ("rho",), STEPS)["rho"]
    assert summary["actions"][:upto + 1] == ep.actions[:upto + 1].tolist()
    assert np.allclose(means[:upto + 1], ep.means[1:upto + 2], atol=1e-5)  # float32 fixes
    assert [sorted(f) for f in fed[:upto + 1]] == [
        [i + 1 for i in (0, 1) if ep.fed[t, i]] for t in range(upto + 1)]

    # -- every gimbal command was ACKed and the mock's sensor pointed at the commanded sector
    world = truth(tmp_path)
    assert [w["step"] for w in world] == list(range(STEPS))
    limits = msg.Limits("sector_tracking", 2, (5, 5), (2, 2), C)
    reports: dict[tuple[int, int], msg.SensorReport] = {}
    for r in recs:
        if r["kind"] == "packet" and r["accepted"] and r["key"].endswith("/history"):
            pkt = msg.decode(r["packet"], limits, key=r["key"])
            for e, rep in zip(pkt.entries, pkt.detections or (), strict=False):
                if e is not None and rep is not None:
                    reports[(pkt.agent, e.step)] = rep
    changes = [0, 0]
    for t, w in enumerate(world):
        yaws = fan_yaws(params, anchors[t // C])
        assert all(w["acted"])
        for i in range(2):
            want = as_float32(yaws[i][summary["actions"][t][i]])
            assert w["yaw_deg"][i] == want, (t, i)  # what the world sensed with
            changes[i] += t == 0 or world[t - 1]["yaw_deg"][i] != want
            rep = reports.get((i + 1, t))
            if rep is not None:  # what the agent reported: the ACKed yaw and the detection
                assert rep.yaw_deg == want
                if w["delivered"][i] == 1:
                    assert rep.point == pytest.approx(w["points"][i], abs=1e-6)
                else:
                    assert rep.point is None
    # one accepted (ACKed) pointing command per change of sector, no more, no fewer
    assert world[-1]["gimbal_commands"] == changes
    assert len(reports) >= 2 * 3 * C  # the histories of the closed periods at least

    # -- the log replays: beliefs, rewards and the KF recomputed from the logged packets
    rep = run.replay()
    assert rep.returncode == 0, rep.stdout + rep.stderr
    assert "everything matches the log" in rep.stdout
    assert "restarted 1 time(s)" in rep.stdout
    assert "max |difference| 0" in rep.stdout


def test_fan_anchor_step_is_refused_with_the_key_named(tmp_path, capsys):
    from rhodec_mav.cli.main import main
    from rhodec_mav.runtime.processes import free_port

    text = Path(SECTOR).read_text().replace('fan_anchor = "plan"', 'fan_anchor = "step"')
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    parse_mission(text)  # fine for the simulated experiment ...
    with pytest.raises(MissionError, match="domain.fan_anchor"):
        SectorModelProvider(runtime_settings(load_mission(bad)))
    # ... and a one-line error from the ground station, no traceback
    code = main(["run", "--mission", str(bad), "--listen", f"tcp/127.0.0.1:{free_port()}",
                 "--log", str(tmp_path / "log.jsonl"), "--quiet", "--startup-timeout", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "domain.fan_anchor" in err[0], err
