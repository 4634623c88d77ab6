"""Logging in every process (rhodec_mav/logs.py): ``--log-format json`` gives one JSON object per
line with time, level, logger and message (plus agent / step / epoch where they apply) in each
process's log file, ``--log-level warning`` drops the info lines, and the live step view stays
on stdout as it was. The demo (3 steps, period 0) starts the SITL, the agents and the ground
station with the options it was given."""

from __future__ import annotations

import json
import logging
import re
import subprocess
import sys

from rhodec_mav.logs import setup_logging
from tests.conftest import REPO

LINE = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z (DEBUG|INFO|WARNING|ERROR) \S+: ")


def demo(tmp_path, *extra: str) -> subprocess.CompletedProcess[str]:
    out = subprocess.run(
        [sys.executable, "-m", "rhodec_mav.cli.main", "demo", "--steps", "3", "--period", "0",
         "--workdir", str(tmp_path), *extra], capture_output=True, text=True, timeout=180,
        cwd=REPO)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    return out


def records(path) -> list[dict]:
    lines = path.read_text().splitlines()
    assert lines, f"{path} is empty"
    return [json.loads(x) for x in lines]  # every line is one JSON object


def test_json_lines_in_every_process_log_and_the_view_on_stdout(tmp_path):
    out = demo(tmp_path, "--log-format", "json")
    assert "step   0 |" in out.stdout and "step   2 |" in out.stdout  # the live view, unchanged
    assert not any(x.startswith("{") for x in out.stdout.splitlines())
    for name in ("agent-1.log", "agent-2.log", "mission-log.gcs.log", "sitl.log"):
        for r in records(tmp_path / name):
            assert {"time", "level", "logger", "message"} <= r.keys(), r
            assert r["level"] in ("DEBUG", "INFO", "WARNING", "ERROR")
    agent = records(tmp_path / "agent-1.log")
    assert {r["logger"] for r in agent} >= {"rhodec_mav.runtime.agent"}
    steps = [r for r in agent if r.get("step") is not None and "epoch" in r]
    assert [r["step"] for r in steps] == [0, 1, 2] and all(r["agent"] == 1 for r in steps)
    gcs = records(tmp_path / "mission-log.gcs.log")
    view = [r for r in gcs if r["logger"] == "rhodec_mav.runtime.ground_station"
            and r.get("step") is not None]
    assert [r["step"] for r in view] == [0, 1, 2] and view[0]["message"].startswith("step   0 |")
    sitl = records(tmp_path / "sitl.log")
    assert any(r["logger"] == "sitl_mock.cli" and "world model" in r["message"] for r in sitl)


def test_log_level_warning_drops_the_info_lines(tmp_path):
    out = demo(tmp_path, "--log-level", "warning")
    assert "step   2 |" in out.stdout  # the view is not logging
    for name in ("agent-1.log", "agent-2.log", "mission-log.gcs.log", "sitl.log"):
        path = tmp_path / name
        assert path.exists()
        text = path.read_text()
        assert " INFO " not in text and " DEBUG " not in text, (name, text[:500])


def test_text_lines_have_time_level_and_logger(tmp_path):
    demo(tmp_path)
    for name in ("agent-1.log", "mission-log.gcs.log", "sitl.log"):
        lines = (tmp_path / name).read_text().splitlines()
        assert lines and all(LINE.match(x) for x in lines), (name, lines[:3])
    text = (tmp_path / "agent-1.log").read_text()
    assert "INFO rhodec_mav.runtime.agent: agent 1: step 2 epoch 0" in text


def test_setup_logging_formats_levels_and_file(tmp_path, capsys):
    f = tmp_path / "sub" / "x.log"
    try:
        setup_logging("warning", "json", f)
        log = logging.getLogger("rhodec_mav.test")
        log.info("dropped")
        log.warning("kept %d", 7, extra={"agent": 2, "step": 5})
        log.warning("view only in the file", extra={"view": True})
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1
        r = json.loads(err[0])
        assert (r["level"], r["logger"], r["message"], r["agent"], r["step"]) == (
            "WARNING", "rhodec_mav.test", "kept 7", 2, 5)
        lines = f.read_text().splitlines()
        assert [json.loads(x)["message"] for x in lines] == ["kept 7", "view only in the file"]
    finally:
        setup_logging()  # back to the defaults for the tests that follow


def test_every_command_has_the_log_options():
    for argv in (["rhodec_mav.cli.main", "solve", "--help"],
                 ["rhodec_mav.cli.main", "run", "--help"],
                 ["rhodec_mav.cli.main", "demo", "--help"],
                 ["rhodec_mav.runtime.agent", "--help"],
                 ["sitl_mock", "--help"]):
        out = subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True,
                             timeout=60, cwd=REPO)
        assert out.returncode == 0 and "--log-level" in out.stdout, argv
        assert "--log-format" in out.stdout, argv


def test_the_demo_relays_the_view_to_stdout_and_the_ground_stations_records_to_stderr():
    """What the ground station writes on its one pipe (stdout and stderr): the view lines go to
    the demo's stdout, its log records (text or JSON: a stall warning, say) to the demo's
    stderr, the summary block nowhere (the demo prints its own); every line is kept."""
    import io
    from collections import deque

    from rhodec_mav.cli.demo import _relay

    text = ("step   0 | MAV1 camera z=l1  | MAV2 camera z=l4  | H(b)= 2.000 bits\n"
            "  plan epoch 1 for steps 3..5: value -7.1599\n"
            "2026-12-18T10:43:39.801Z WARNING rhodec_mav.runtime.stall_clock: stalled\n"
            '{"time": "2026-12-18T10:43:39.801Z", "level": "WARNING", "message": "stalled"}\n'
            "distributed run: mission two_mav_tracking\n"
            "  steps on policy: 3\n")
    out, err, keep = io.StringIO(), io.StringIO(), deque()
    _relay(io.StringIO(text), out, keep, err)
    lines = text.splitlines(keepends=True)
    assert out.getvalue() == lines[0] + lines[1]
    assert err.getvalue() == lines[2] + lines[3]
    assert list(keep) == lines
    # what the relay tells apart is what both formatters write
    from rhodec_mav.log_formats import RECORD_LINE, JsonFormatter, TextFormatter

    rec = logging.LogRecord("rhodec_mav.x", logging.WARNING, "", 0, "stalled", None, None)
    assert all(RECORD_LINE.match(f.format(rec)) for f in (TextFormatter(), JsonFormatter()))
    assert not RECORD_LINE.match(lines[0]) and not RECORD_LINE.match(lines[1])
