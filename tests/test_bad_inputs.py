"""Issue #13 point 5: every bad input of the issue's list is refused with one line on stderr,
exit status 2 and no traceback — each command line run as a subprocess (the cheap cases in
parallel, in one test), plus the in-process checks of NaN and ±inf in every numeric field.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from tests.conftest import REPO

MISSION = REPO / "missions" / "two_mav_tracking.toml"
GCS = ("rhodec_mav.cli.main",)
AGENT = ("rhodec_mav.runtime.agent",)
SITL = ("sitl_mock",)


def _mission_with(tmp: Path, name: str, old: str, new: str) -> str:
    text = MISSION.read_text(encoding="utf-8")
    assert old in text, old
    path = tmp / name
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return str(path)


def _named(tmp: Path, fname: str, mission_name: str) -> str:
    return _mission_with(tmp, fname, 'name = "two_mav_tracking"',
                         f"name = {json.dumps(mission_name)}")


def _fixtures(tmp: Path) -> dict[str, str]:
    """The bad files of the table, written to ``tmp``."""
    f: dict[str, str] = {}
    f["alpha_nan"] = _mission_with(tmp, "alpha_nan.toml", "alpha = 1.0", "alpha = nan")
    f["sensor_nan"] = _mission_with(tmp, "sensor_nan.toml", "camera = [[0.6, 0.3]",
                                    "camera = [[nan, 0.3]")
    f["runtime_inf"] = _mission_with(tmp, "runtime_inf.toml", "step_period = 1.0",
                                     "step_period = inf")
    (tmp / "latin1.toml").write_bytes(MISSION.read_bytes().replace(b"# The", b"# \xe9\xff The"))
    f["latin1"] = str(tmp / "latin1.toml")
    (tmp / "deep.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    f["deep"] = str(tmp / "deep.toml")
    for link in ("zero.toml", "zero.dpomdp"):
        os.symlink("/dev/zero", tmp / link)
    f["zero_toml"], f["zero_dpomdp"] = str(tmp / "zero.toml"), str(tmp / "zero.dpomdp")
    (tmp / "zero_domain.toml").write_text(
        '[mission]\nname = "z"\n[domain]\nkind = "dpomdp"\nfile = "/dev/zero"\n')
    f["zero_domain"] = str(tmp / "zero_domain.toml")
    for tag, name in (("slash", "a/b"), ("star", "a*"), ("dollar", "$x"), ("empty", ""),
                      ("long", "m" * 100_000)):
        f[f"name_{tag}"] = _named(tmp, f"name_{tag}.toml", name)
    # policy files: non-UTF-8, NaN in the planned-for record
    (tmp / "latin1.json").write_bytes(b'{"schema": "rhodec-mav/policy", "x": "\xe9"}')
    f["policy_latin1"] = str(tmp / "latin1.json")
    (tmp / "nan.json").write_text('{"schema": "rhodec-mav/policy", "value": NaN}')
    f["policy_nan"] = str(tmp / "nan.json")
    (tmp / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    f["policy_deep"] = str(tmp / "deep.json")
    f.update(_bad_logs(tmp))
    return f


def _bad_logs(tmp: Path) -> dict[str, str]:
    """Mission logs with NaN in a belief, a prior, a reward, an overflowing number, a step
    written as a string (each a header plus one bad record, as replay reads them)."""
    header = {"seq": 0, "t": 0.0, "kind": "header", "log_version": 1,
              "mission": "two_mav_tracking", "mission_file": str(MISSION), "b0": [0.125] * 8}
    step = {"seq": 1, "t": 0.0, "kind": "step", "step": 0, "used": {"1": None, "2": None},
            "belief": [0.125] * 8, "rho": -1.0, "actions": [0, 0]}
    bad = {
        "log_nan_belief": '"belief":[NaN,0.125]',
        "log_nan_prior": None,  # the header's b0
        "log_nan_reward": '"rho":NaN',
        "log_inf": '"rho":1e999',
        "log_step_string": '"step":"3"',
    }
    out = {}
    for name, repl in bad.items():
        h = json.dumps(header, separators=(",", ":"))
        s = json.dumps(step, separators=(",", ":"))
        if repl is None:
            h = h.replace('"b0":[0.125', '"b0":[NaN')
        else:
            key = repl.split(":")[0]
            start = s.index(key + ":")
            end = s.index("]", start) + 1 if "[" in repl else min(
                i for i in (s.find(",", start), s.find("}", start)) if i > 0)
            s = s[:start] + repl + s[end:]
        (tmp / f"{name}.jsonl").write_text(h + "\n" + s + "\n")
        out[name] = str(tmp / f"{name}.jsonl")
    return out


#: (case id, module, arguments with {fixture} placeholders)
CASES: list[tuple[str, tuple[str, ...], tuple[str, ...]]] = [
    ("solve --belief nan", GCS, ("solve", str(MISSION), "--belief", "nan,0,0,0,0,0,0,1")),
    ("solve --belief inf", GCS, ("solve", str(MISSION), "--belief", "inf,0,0,0,0,0,0,1")),
    ("solve --belief named nan", GCS, ("solve", str(MISSION), "--belief", "l1_neutral=nan")),
    ("solve --alpha nan", GCS, ("solve", str(MISSION), "--alpha", "nan")),
    ("solve --alpha nan --json", GCS, ("solve", str(MISSION), "--alpha", "nan", "--json")),
    ("solve --discount nan", GCS, ("solve", str(MISSION), "--discount", "nan")),
    ("solve --deadline -1", GCS, ("solve", str(MISSION), "--deadline", "-1")),
    ("TOML alpha = nan", GCS, ("solve", "{alpha_nan}")),
    ("TOML sensor nan", GCS, ("solve", "{sensor_nan}")),
    ("TOML runtime inf", GCS, ("solve", "{runtime_inf}")),
    ("mission not UTF-8", GCS, ("solve", "{latin1}")),
    ("TOML nested 5000 deep", GCS, ("solve", "{deep}")),
    ("/dev/zero as mission", GCS, ("solve", "{zero_toml}")),
    ("/dev/zero as .dpomdp", GCS, ("solve", "{zero_dpomdp}")),
    ("/dev/zero in a mission", GCS, ("solve", "{zero_domain}")),
    ("name with /", GCS, ("solve", "{name_slash}")),
    ("name with *", GCS, ("solve", "{name_star}")),
    ("name with $", GCS, ("solve", "{name_dollar}")),
    ("empty name", GCS, ("solve", "{name_empty}")),
    ("100000-char name", GCS, ("solve", "{name_long}")),
    ("run: name with /", GCS, ("run", "--mission", "{name_slash}", "--timeout", "5")),
    ("run: 100000-char name", GCS, ("run", "--mission", "{name_long}", "--timeout", "5")),
    ("--policy-out /proc/version", GCS, ("solve", str(MISSION), "--horizon", "1",
                                         "--policy-out", "/proc/version")),
    ("evaluate --episodes -1", GCS, ("evaluate", str(MISSION), "{policy_nan}", "--episodes",
                                     "-1")),
    ("policy not UTF-8", GCS, ("evaluate", str(MISSION), "{policy_latin1}")),
    ("policy with NaN", GCS, ("evaluate", str(MISSION), "{policy_nan}")),
    ("policy nested deep", GCS, ("evaluate", str(MISSION), "{policy_deep}")),
    ("replay NaN belief", GCS, ("replay", "{log_nan_belief}")),
    ("replay NaN prior", GCS, ("replay", "{log_nan_prior}")),
    ("replay NaN reward", GCS, ("replay", "{log_nan_reward}")),
    ("replay 1e999", GCS, ("replay", "{log_inf}")),
    ("replay step as string", GCS, ("replay", "{log_step_string}")),
    ("run --step-period nan", GCS, ("run", "--mission", str(MISSION), "--step-period", "nan")),
    ("agent name with *", AGENT, ("--mission", "{name_star}", "--agent", "1", "--mavlink",
                                  "udpout:127.0.0.1:14561")),
    ("agent --mavlink /dev/ttyUSB0", AGENT, ("--mission", str(MISSION), "--agent", "1",
                                             "--mavlink", "/dev/ttyUSB0")),
    ("agent UDP port 70000", AGENT, ("--mission", str(MISSION), "--agent", "1", "--mavlink",
                                     "udpout:127.0.0.1:70000")),
    ("agent --heartbeat-timeout nan", AGENT, ("--mission", str(MISSION), "--agent", "1",
                                              "--mavlink", "udpout:127.0.0.1:14561",
                                              "--heartbeat-timeout", "nan")),
    ("sitl --mavs 0", SITL, ("--mavs", "0")),
    ("sitl --mavs 1000000", SITL, ("--mavs", "1000000")),
    ("sitl --base-port 70000", SITL, ("--base-port", "70000")),
    ("sitl --base-port 65535 (MAV 2 beyond)", SITL, ("--base-port", "65535")),
    ("sitl --steps -1", SITL, ("--steps", "-1")),
    ("sitl --duration nan", SITL, ("--duration", "nan")),
    ("sitl --delay nan", SITL, ("--delay", "nan")),
    ("sitl --loss inf", SITL, ("--loss", "inf")),
    ("sitl --step-timeout -1", SITL, ("--step-timeout", "-1")),
    ("sitl --heartbeat 0", SITL, ("--heartbeat", "0")),
    ("sitl mission name with $", SITL, ("--mission", "{name_dollar}")),
]


def _run(module: tuple[str, ...], args: tuple[str, ...], files: dict[str, str]
         ) -> subprocess.CompletedProcess[str]:
    argv = [a.format(**files) if a.startswith("{") else a for a in args]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", *module, *argv], capture_output=True,
                          text=True, timeout=120, env=env, cwd=str(REPO), check=False)


#: What the forked cases' warm interpreter imports once (tests/fork_runner.py).
#: (not the programs' own entry modules: ``-m`` runs those fresh)
PRELOAD = ("numpy", "pymavlink.mavutil", "rhodec_mav.mission", "rhodec_mav.runtime.agent",
           "rhodec_mav.runtime.mavlink_backend", "sitl_mock.cli")


def test_every_bad_input_is_one_line_and_exit_2(tmp_path):
    """The first case of each program in a fresh interpreter (nothing else on stderr from
    its start-up either), the others as forked children of a warm one (fork_runner.py: the
    same process semantics, without importing numpy and the rest 50 times)."""
    from tests.fork_runner import ForkServer

    files = _fixtures(tmp_path)
    fresh = {CASES.index(next(c for c in CASES if c[1] == m)) for m in (GCS, AGENT, SITL)}
    env = dict(os.environ, PYTHONPATH=str(REPO))
    servers = [ForkServer(PRELOAD, cwd=REPO, env=env) for _ in range(2)]

    def one(i: int) -> subprocess.CompletedProcess[str]:
        _, module, args = CASES[i]
        if i in fresh:
            return _run(module, args, files)
        argv = [a.format(**files) if a.startswith("{") else a for a in args]
        return servers[i % 2].run(module[0], argv)

    try:
        with ThreadPoolExecutor(max_workers=4) as pool:
            results = list(pool.map(one, range(len(CASES))))
    finally:
        for s in servers:
            s.close()
    failures = []
    for (name, _, _), res in zip(CASES, results, strict=True):
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        ok = (res.returncode == 2 and len(lines) == 1 and "Traceback" not in res.stderr
              and "error" in lines[0] and "NaN" not in res.stdout and len(lines[0]) < 400)
        if not ok:
            failures.append(f"{name}: exit {res.returncode}, stderr {res.stderr[-600:]!r}, "
                            f"stdout {res.stdout[-200:]!r}")
    assert not failures, "\n".join(failures)


def test_json_output_never_holds_nan(capsys):
    """``solve --json`` prints strict JSON (``allow_nan=False``) even where a statistic is not
    finite: a value that cannot be represented becomes null."""
    from rhodec_mav.cli.plan import _json_safe

    out = json.dumps(_json_safe({"a": float("nan"), "b": [float("inf"), 1.0]}), allow_nan=False)
    assert json.loads(out) == {"a": None, "b": [None, 1.0]}


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_refused_in_models_packets_and_parameters(bad):
    from rhodec_mav.domains.mav_tracking import MAVTrackingParams
    from rhodec_mav.domains.sector_tracking import SectorTrackingParams
    from rhodec_mav.mission import load_mission
    from rhodec_mav.model import ModelError, belief_from
    from rhodec_mav.runtime import messages as msg

    model = load_mission(MISSION).model
    with pytest.raises(ModelError):
        model.replace(alpha=bad)
    with pytest.raises(ModelError):
        belief_from([bad] + [0.0] * 7, 8)
    with pytest.raises(ModelError, match="finite"):
        MAVTrackingParams(sensor={"camera": ((bad, 0.3), (0.7, 0.75))})
    with pytest.raises(ModelError, match="finite"):
        MAVTrackingParams(radar_cost=bad)
    with pytest.raises(ModelError, match="finite"):
        SectorTrackingParams(sector_width_deg=bad)
    limits = msg.Limits("two_mav_tracking", 2, (2, 2), (3, 3), 3)
    good = msg.StatusPacket("two_mav_tracking", 1, 0, 0, 0, 0, 1, "policy", 1.0)
    text = msg.encode(good).decode().replace('"sent_at":1.0', f'"sent_at":{json.dumps(bad)}')
    with pytest.raises(msg.PacketError):
        msg.decode(text.encode(), limits, "status")


def test_mission_names_checked_at_load_time():
    from rhodec_mav.mission import MAX_NAME_LENGTH, MissionError, check_mission_name

    for good in ("two_mav_tracking", "a", "m-1.2", "x" * MAX_NAME_LENGTH):
        assert check_mission_name(good) == good
    for bad in ("", "a/b", "a*", "$x", "a b", "é", ".hidden", "-x", "x" * (MAX_NAME_LENGTH + 1)):
        with pytest.raises(MissionError):
            check_mission_name(bad)


def test_file_sizes_are_bounded_before_reading(tmp_path):
    """A file above the bound is refused after reading bound + 1 bytes (not all of it)."""
    from rhodec_mav.errors import InputTooLarge, read_bounded

    big = tmp_path / "big"
    big.write_bytes(b"x" * 1001)
    assert read_bounded(big, limit=1001) == b"x" * 1001
    with pytest.raises(InputTooLarge):
        read_bounded(big, limit=1000)
    with pytest.raises(InputTooLarge):
        read_bounded("/dev/zero", limit=1 << 20)
