"""Start a whole mission as processes on loopback (SITL mock, ground station, one agent per MAV)
on free ports, for the issue-#8 tests and ``benchmarks/soak.py``. Every process is started
through :class:`rhodec_mav.runtime.processes.Processes`, which stops each one by its PID."""

from __future__ import annotations

import gc
import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rhodec_mav.runtime.mission_log import read_log
from rhodec_mav.runtime.processes import (
    Processes,
    agent_cmd,
    free_port,
    gcs_cmd,
    python_cmd,
    start_sitl,
)

REPO = Path(__file__).resolve().parents[1]
MISSION = str(REPO / "missions" / "two_mav_tracking.toml")


#: Agent options of every loopback run: 50 ms per command attempt (the mission's 0.25 s
#: default is sized for a telemetry radio; on loopback a lost datagram is retried sooner).
LOOPBACK_AGENT = ["--command-timeout", "0.05"]


def wait_until(cond: Callable[[], object], timeout: float, what: str) -> None:
    """Poll ``cond`` every 20 ms for at most ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def lines(path: Path) -> list[str]:
    return path.read_text().splitlines() if path.exists() else []


@dataclass
class Run:
    """One launched mission: its processes, ports and files."""

    procs: Processes
    work: Path
    mission: str
    options: list[str]
    gcs_options: list[str]
    endpoint: str
    ports: list[int]
    gcs: subprocess.Popen[Any] | None = None
    agents: list[subprocess.Popen[Any]] = field(default_factory=list)
    sitl: subprocess.Popen[Any] | None = None
    agent_extra: list[str] = field(default_factory=list)
    gcs_starts: int = 0

    @property
    def log(self) -> Path:
        return self.work / "log.jsonl"

    @property
    def key_path(self) -> Path:
        """The mission key the ground station writes next to its log (mission_key.py)."""
        return self.work / "log.jsonl.key"

    @property
    def summary_path(self) -> Path:
        return self.work / "summary.json"

    def start_gcs(self, extra: Sequence[str] = (), env: dict[str, str] | None = None
                  ) -> subprocess.Popen[Any]:
        """(Re)start the ground station on the run's log; ``env``: extra environment (the
        ground station's test hooks)."""
        self.gcs_starts += 1
        out = open(self.work / f"gcs{self.gcs_starts}.out", "w")  # noqa: SIM115
        self.gcs = self.procs.start(
            f"gcs{self.gcs_starts}", gcs_cmd(self.mission, self.endpoint, self.log,
                                             self.gcs_options + list(extra)), out,
            extra_env=env)
        return self.gcs

    def start_agent(self, i: int, tag: str = "", extra: Sequence[str] = ()
                    ) -> subprocess.Popen[Any]:
        out = open(self.work / f"agent{i}{tag}.out", "w")  # noqa: SIM115
        proc = self.procs.start(f"agent{i}{tag}", agent_cmd(
            self.mission, i, self.ports[i - 1], self.endpoint,
            self.options + LOOPBACK_AGENT + ["--mission-key", str(self.key_path)]
            + self.agent_extra + list(extra)), out)
        if len(self.agents) >= i:
            self.agents[i - 1] = proc
        else:
            self.agents.append(proc)
        return proc

    def gcs_out(self) -> str:
        return "\n".join((self.work / f"gcs{k}.out").read_text()[-3000:]
                         for k in range(1, self.gcs_starts + 1)
                         if (self.work / f"gcs{k}.out").exists())

    def summary(self) -> dict[str, Any]:
        return json.loads(self.summary_path.read_text())

    def records(self) -> list[dict[str, Any]]:
        return read_log(self.log)[0]

    def replay(self) -> subprocess.CompletedProcess[str]:
        return subprocess.run(python_cmd("rhodec_mav.cli.main", "replay", str(self.log)),
                              capture_output=True, text=True, timeout=120, cwd=REPO)


def launch(procs: Processes, work: Path, *, c: int = 3, steps: int = 51, period: float = 0.02,
           seed: int = 0, step_timeout: float = 1.0, history_timeout: float = 0.5,
           policy_timeout: float = 5.0, mission: str = MISSION, exact: bool = True,
           sitl_extra: Sequence[str] = (), agent_extra: Sequence[str] = (),
           gcs_extra: Sequence[str] = (), n_agents: int | None = None,
           start_agents: bool = True, timeout: float = 120.0, endpoint: str | None = None,
           gcs_env: dict[str, str] | None = None) -> Run:
    """Start SITL, ground station (with ``gcs_env`` added to its environment) and the agents
    of one mission; returns the :class:`Run`."""
    options = ["--c", str(c), "--steps", str(steps), "--seed", str(seed),
               "--step-period", str(period), "--policy-timeout", str(policy_timeout),
               "--history-timeout", str(history_timeout), "--startup-timeout", "30"]
    sitl, ports = start_sitl(procs, mission, seed, steps, step_timeout, work / "truth.jsonl",
                             extra=list(sitl_extra))
    endpoint = endpoint or f"tcp/127.0.0.1:{free_port()}"
    gcs_options = options + (["--exact"] if exact else []) + [
        "--summary-json", str(work / "summary.json"), "--timeout", str(timeout), "--quiet",
        *gcs_extra]
    run = Run(procs, work, mission, options, gcs_options, endpoint, ports, sitl=sitl,
              agent_extra=list(agent_extra))
    run.start_gcs(env=gcs_env)
    if start_agents:
        for i in range(1, (n_agents or len(ports)) + 1):
            run.start_agent(i)
    return run


def truth(work: Path) -> list[dict[str, Any]]:
    """The SITL mock's ground-truth step records."""
    return [json.loads(x) for x in lines(work / "truth.jsonl")[1:]]


def true_outcome(work: Path, mission: str = MISSION) -> dict[str, Any]:
    """What the team really achieved, from the SITL mock's ground truth: the joint belief
    filtered with the observations the world delivered and the actions it counted, and the
    mission's total reward ρ under the mission's objective (the in-process simulator's
    formula). Independent of what reached the ground station."""
    import numpy as np

    from rhodec_mav.belief import ZeroProbabilityHistory
    from rhodec_mav.mission import load_mission
    from rhodec_mav.runtime.joint_belief import step_belief
    from rhodec_mav.runtime.summary import episode_total

    model = load_mission(mission).model
    recs = truth(work)
    b = np.array(model.b0, dtype=float)
    beliefs = [b]
    joint = []
    for r in recs:
        acts = [int(a) for a in r["actions"]]
        obs = [None if z is None else int(z) for z in r["delivered"]]
        try:
            b, _ = step_belief(model, b, acts, obs)
        except ZeroProbabilityHistory:
            b, _ = step_belief(model, b, acts, [None] * len(acts))
        beliefs.append(b)
        joint.append(int(r["joint_action"]))
    total, _, _ = episode_total(model, np.asarray(beliefs), np.asarray(joint, dtype=int),
                                model.objective)
    return {"steps": len(recs), "total_reward": total,
            "missed": sum(1 for r in recs if not all(r["acted"])),
            "joint_actions": joint}


def agent_rules(work: Path, n_agents: int, steps: int, tag: str = "") -> dict[str, int]:
    """Steps on the planned policy (every agent's rule ``policy``) and on fallback (any agent
    on ``fallback`` / ``missed`` / no line for the step), from the agents' own logs."""
    import re

    pat = re.compile(r"agent \d+: step (\d+) epoch -?\d+ (\w+):")
    rules: dict[int, dict[int, str]] = {}
    for i in range(1, n_agents + 1):
        for f in sorted(work.glob(f"agent{i}{tag}*.out")):
            for line in lines(f):
                m = pat.search(line)  # after the log record's time, level, logger
                if m:
                    rules.setdefault(int(m.group(1)), {})[i] = m.group(2)
    on_policy = sum(1 for t in range(steps)
                    if len(rules.get(t, {})) == n_agents
                    and all(r == "policy" for r in rules[t].values()))
    return {"policy": on_policy, "fallback": steps - on_policy}


def fly_in_process(gs: Any, agents: Sequence[Any], log: Any, timeout: float = 60.0,
                   before_run: Callable[[], None] | None = None) -> Any:
    """Run a started in-process ground station ``gs`` with ``agents`` as threads until the
    mission ends (``gs.run(timeout)``), join them (10 s each), close ``log``; returns the
    summary. ``before_run``: called once the agents' threads run, before the station's loop."""
    threads = [threading.Thread(target=a.run, daemon=True) for a in agents]
    for t in threads:
        t.start()
    if before_run is not None:
        before_run()
    summary = gs.run(timeout=timeout)
    for t in threads:
        t.join(10)
    log.close()
    return summary


def hold_the_interpreter(seconds: float) -> None:
    """Stall every other Python thread of this process for ``seconds``: keep the interpreter
    lock in a busy loop, with a switch interval longer than the loop (a thread that starts
    waiting for the lock then waits for the loop to end), as a paused process would. The
    garbage of earlier tests is collected first and the collector is off meanwhile: a
    finalizer run inside the loop (a socket closed, a thread joined) would let go of the lock."""
    gc.collect()
    gc.disable()
    old = sys.getswitchinterval()
    sys.setswitchinterval(seconds + 5.0)
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pass
    finally:
        sys.setswitchinterval(old)
        gc.enable()
