"""Issue #14, item 1: the running sector mission (SITL mock + two agents + ground station, real
processes on loopback, step period 0) and the in-process experiment (experiments/sectors.py)
are the same run for the same seed — every joint action, every detection fed to the KF and the
KF mean after every step (to 1e-9) — now that both observe "detected inside the chosen sector"
(before the KF's gate; docs/sector_tracking.md, "One observation semantics").

A detection and the gimbal yaw travel as MAVLink floats (float32), so the in-process run here
senses with the sector of the float32 yaw and rounds each point to float32, as the mock does;
nothing else is adapted. The mission is the packaged one (h = c = 3, objective
each_step_and_final): with the fast exact planner (planners/structured.py) 100 steps on 3 seeds
fit the test budget on two shared cores."""

from __future__ import annotations

import contextlib
import subprocess
from dataclasses import replace

import numpy as np
import pytest

import rhodec_mav.experiments.sectors as sectors
from rhodec_mav.domains.sector_simulation import Report
from rhodec_mav.mission import load_mission
from rhodec_mav.runtime.processes import Processes
from rhodec_mav.runtime.sector_payload import as_float32
from rhodec_mav.runtime.sector_planning import mission_params, sector_for_yaw, yaw_from_direction
from tests.conftest import REPO
from tests.runtime_harness import launch

#: one pytest-xdist unit, so that its module fixture (three missions, ~36 s) is built once
pytestmark = pytest.mark.xdist_group("test_sector_equivalence")

STEPS = 100
SEEDS = (0, 1, 2)
MISSION = str(REPO / "missions" / "sector_tracking.toml")


def _float32_sense(orig):
    """``sense`` as the mock runs it: with the sector of the float32 gimbal yaw the vehicle
    reports (a uniform point of the sector depends on its direction) and the point rounded to
    the float32 of its MAVLink field."""
    def sense(params, sector, target, fraction, draws) -> Report:
        k = [tuple(map(float, o)) for o in params.observers].index(tuple(sector.origin))
        yaw = as_float32(yaw_from_direction(sector.direction))
        rep = orig(params, sector_for_yaw(params, k, yaw), target, fraction, draws)
        if rep.point is None:
            return rep
        pt = np.array([as_float32(v) for v in rep.point])
        return Report(rep.corrupted, rep.detected, pt, rep.fed)
    return sense


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """seed → (the running mission, the in-process experiment's episode): the three seeds'
    missions run at once (each its own SITL, agents and station; they share nothing but the
    machine — with step period 0 and 60 s timeouts the run does not depend on its speed),
    the in-process episodes computed here meanwhile, the missions finished before the first
    test checks its seed."""
    H = load_mission(MISSION).horizon
    procs = Processes()
    try:
        out = {seed: launch(procs, tmp_path_factory.mktemp(f"seed{seed}"), c=H, steps=STEPS,
                            period=0.0, seed=seed, mission=MISSION, policy_timeout=60.0,
                            history_timeout=30.0, step_timeout=30.0, timeout=300)
               for seed in SEEDS}
        params = replace(mission_params(load_mission(MISSION)), steps=STEPS)
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(sectors, "sense", _float32_sense(sectors.sense))
            episodes = {seed: sectors.run_seed(params, seed, ("rho",), STEPS)["rho"]
                        for seed in SEEDS}
        for run in out.values():  # (a process still running fails its seed's test)
            for p, limit in ((run.gcs, 300), *((a, 30) for a in run.agents)):
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(limit)
        yield {seed: (out[seed], episodes[seed]) for seed in SEEDS}
    finally:
        procs.stop_all()


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_distributed_run_equals_the_in_process_experiment(runs, seed):
    mission = MISSION
    H = load_mission(mission).horizon
    assert H == 3 and load_mission(mission).communication_period == H
    run, ep = runs[seed]
    assert run.gcs is not None
    assert run.gcs.wait(1) == 0, run.gcs_out()
    for a in run.agents:
        assert a.wait(1) == 0
    summary = run.summary()
    assert summary["policy_steps"] == STEPS  # every step on its epoch's planned policy
    periods = {r["period"]: r for r in run.records() if r["kind"] == "period"}
    fed = [f for k in sorted(periods) for f in periods[k]["model_state"]["fed"]]
    means = np.array([m for k in sorted(periods) for m in periods[k]["model_state"]["step_means"]])
    n = len(fed)
    assert n >= STEPS - H  # every closed period (the last one's histories close the mission)

    assert summary["actions"] == ep.actions.tolist()
    assert [sorted(f) for f in fed] == [[i + 1 for i in (0, 1) if ep.fed[t, i]]
                                        for t in range(n)]
    assert sum(len(f) for f in fed) > 0
    np.testing.assert_allclose(means, ep.means[1:n + 1], rtol=0, atol=1e-9)
