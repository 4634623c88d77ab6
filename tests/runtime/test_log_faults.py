"""Issue #13 point 4: a mission log write that fails (ENOSPC, EIO) is reported in one line, the
ground station keeps planning from memory and retries, the agents are told (policy packets,
the status queryable), and nothing already written is lost — via a fake system call and via a
real 60 kB tmpfs (skipped with the reason when it cannot be mounted)."""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest

from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime import mission_log as ml
from rhodec_mav.runtime.mission_log import MissionLog, read_log
from rhodec_mav.runtime.replay import verify_log
from tests.runtime.test_ground_station import run


class FlakyDisk:
    """``os.write`` / ``os.fsync`` stand-ins that fail with ``err`` on calls ``first`` ..
    ``last`` (counted from 1), and write only part of the data on the call before."""

    def __init__(self, err: int, first: int, last: int, fsync_too: bool = False,
                 seconds: float | None = None) -> None:
        self.err, self.first, self.last, self.fsync_too = err, first, last, fsync_too
        self.seconds = seconds  # fail this long after the first failure instead (if given)
        self.until: float | None = None
        self.calls = 0
        self.refused = 0
        self.real_write, self.real_fsync = os.write, os.fsync

    def failing(self) -> bool:
        if self.seconds is not None and self.calls >= self.first:
            if self.until is None:
                self.until = time.monotonic() + self.seconds
            return time.monotonic() < self.until
        return self.first <= self.calls <= self.last

    def write(self, fd: int, data: bytes) -> int:
        self.calls += 1
        if self.failing():
            self.refused += 1
            raise OSError(self.err, os.strerror(self.err))
        if self.calls == self.first - 1 and len(data) > 10:
            return self.real_write(fd, data[: len(data) // 2])  # a short write
        return self.real_write(fd, data)

    def fsync(self, fd: int) -> None:
        if self.fsync_too and self.failing():
            raise OSError(self.err, os.strerror(self.err))
        self.real_fsync(fd)


def _seqs(path: Path) -> list[int]:
    return [json.loads(line)["seq"] for line in path.read_text().splitlines()]


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EIO])
def test_failed_writes_are_kept_retried_and_reported_once(tmp_path, monkeypatch, err):
    disk = FlakyDisk(err, first=6, last=40, fsync_too=err == errno.EIO)
    monkeypatch.setattr(ml, "_os_write", disk.write)
    monkeypatch.setattr(ml, "_os_fsync", disk.fsync)
    monkeypatch.setattr(ml, "RETRY_INTERVAL", 0.0)
    said: list[str] = []
    log = MissionLog(tmp_path / "log.jsonl", sync="always", report=said.append)
    before = None
    for i in range(60):
        log.write("header" if i == 0 else "note", log_version=1, i=i)
        if disk.failing() and before is None:
            before = (tmp_path / "log.jsonl").read_bytes()
            assert log.state()["degraded"] and log.state()["pending"] >= 1
            # the records not in the file are read back from memory, in order
            assert [r["i"] for r in ml.iter_records(log)] == list(range(i + 1))
    log.close()
    assert disk.refused > 0
    data = (tmp_path / "log.jsonl").read_bytes()
    assert before is not None and data.startswith(before)  # nothing written was lost
    assert _seqs(tmp_path / "log.jsonl") == list(range(60))  # each record once, in order
    assert [json.loads(x)["i"] for x in data.splitlines()] == list(range(60))
    assert len(said) == 2 and "write failed" in said[0] and os.strerror(err) in said[0]
    assert "writable again" in said[1]
    assert not log.state()["degraded"]


def test_a_log_that_never_recovers_reports_what_is_missing(tmp_path, monkeypatch):
    disk = FlakyDisk(errno.ENOSPC, first=3, last=10**9)
    monkeypatch.setattr(ml, "_os_write", disk.write)
    said: list[str] = []
    log = MissionLog(tmp_path / "log.jsonl", report=said.append)
    for i in range(10):
        log.write("header" if i == 0 else "note", log_version=1, i=i)
    log.close(wait=0.3)
    assert log.state()["pending"] == 9  # record 1 was written only in part (short write)
    assert said[-1].startswith("rhodec-gcs: error:") and "9 record(s) could not be written" \
        in said[-1]
    assert len(said) == 2


def test_ground_station_plans_on_through_enospc_and_agents_are_told(tmp_path, monkeypatch,
                                                                   capfd):
    """A whole (in-process) mission whose log refuses writes for a while: the same run as
    without the fault, a complete log that replays, the agents and the status queryable told."""
    ref_s, _, _, ref_summary, _, _ = run(tmp_path / "ref", steps=12)
    disk = FlakyDisk(errno.ENOSPC, first=25, last=0, seconds=1.0)
    monkeypatch.setattr(ml, "_os_write", disk.write)
    seen: dict[str, object] = {}

    def watch(gs):
        def ask_when_degraded():  # what `rhodec-gcs status` would get
            end = time.monotonic() + 30
            while time.monotonic() < end and gs.log.degraded is None:
                time.sleep(0.002)
            seen["status"] = msg.decode(gs._answer_status("", b""), ref_s.limits,
                                        "gcs_status")
        threading.Thread(target=ask_when_degraded, daemon=True).start()

    s, gs, agents, summary, _, _ = run(tmp_path, steps=12, watch=watch)
    assert disk.refused > 0
    assert summary is not None
    assert summary["joint_actions"] == ref_summary["joint_actions"]
    assert summary["total_reward"] == ref_summary["total_reward"]
    status = seen["status"]
    assert isinstance(status, msg.GcsStatusPacket) and status.log["degraded"]
    assert any("mission log cannot be written" in line for a in agents for line in a.log_lines)
    # the log's own one-line notices (other lines may come from a logging handler an earlier
    # in-process test installed: the agents' own notices also name the mission log)
    err = [ln for ln in capfd.readouterr().err.splitlines()
           if ln.startswith("rhodec-gcs:") and "mission log" in ln]
    assert len(err) == 2 and "No space left on device" in err[0] and "writable again" in err[1]
    records, problems = read_log(tmp_path / "log.jsonl")
    assert not problems and [r["seq"] for r in records] == list(range(len(records)))
    _, checks, _ = verify_log(tmp_path / "log.jsonl")
    assert checks["matches"] and checks["complete"] and checks.get("summary_matches")


def test_policy_and_status_packets_carry_the_log_field():
    limits = msg.Limits("m", 2, (2, 2), (3, 3), 3)
    pol = msg.PolicyPacket("m", 1, 0, 1, 3, 3, ((0,),), 0.0, 1.0, log_degraded=True)
    back = msg.decode(msg.encode(pol), limits, "policy")
    assert isinstance(back, msg.PolicyPacket) and back.log_degraded
    plain = msg.PolicyPacket("m", 1, 0, 1, 3, 3, ((0,),), 0.0, 1.0)
    assert "log" not in json.loads(msg.encode(plain))
    # the flag is part of what the mission key signs: a flagged signed packet verifies
    from rhodec_mav.runtime.mission_key import PacketAuth

    key = bytes(range(32))
    signed = msg.encode(dataclasses.replace(plain, log_degraded=True), PacketAuth(key, "i" * 16, 3))
    flagged = msg.decode(signed, limits, "policy", auth=PacketAuth(key, "i" * 16))
    assert flagged.log_degraded
    st = msg.GcsStatusPacket("m", 0, 1, 2, {}, {}, log={"degraded": True, "pending": 4})
    assert msg.decode(msg.encode(st), limits, "gcs_status").log == {"degraded": True,
                                                                      "pending": 4}
    bad = json.loads(msg.encode(pol))
    bad["log"]["version"] = 2
    with pytest.raises(msg.PacketError) as info:
        msg.decode(json.dumps(bad).encode(), limits, "policy")
    assert info.value.reason == "version"


@pytest.fixture
def small_tmpfs(tmp_path):
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=60k", "tmpfs", str(mnt)],
                         capture_output=True, text=True, check=False)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a 60 kB tmpfs: {res.stderr.strip() or res.returncode}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_real_enospc_on_a_60k_tmpfs(tmp_path, small_tmpfs, capfd):
    """The log on a 60 kB tmpfs that fills up mid-run; space is freed once the ground
    station reports the log degraded, and the log completes and replays."""
    filler = small_tmpfs / "filler"
    with open(filler, "wb") as fh:  # leave ~8 kB
        try:
            fh.write(b"\0" * (60 * 1024))
        except OSError:
            pass
    size = filler.stat().st_size
    os.truncate(filler, max(0, size - 8 * 1024))
    log_path = small_tmpfs / "log.jsonl"
    freed = threading.Event()

    def watch(gs):
        def free_when_degraded():
            end = time.monotonic() + 60
            while time.monotonic() < end and not freed.is_set():
                if gs.log.degraded is not None:
                    time.sleep(0.3)  # plan on from memory for a while
                    filler.unlink()
                    freed.set()
                    return
                time.sleep(0.01)
        threading.Thread(target=free_when_degraded, daemon=True).start()

    import tests.runtime.test_ground_station as harness

    real = harness.MissionLog
    harness_log = lambda path, **kw: real(log_path, **kw)  # noqa: E731
    try:
        harness.MissionLog = harness_log
        _, gs, _, summary, _, _ = run(tmp_path, steps=12, watch=watch)
    finally:
        harness.MissionLog = real
    assert freed.is_set(), "the 60 kB tmpfs never filled"
    assert summary is not None
    err = capfd.readouterr().err
    assert "No space left on device" in err and "writable again" in err
    copy = tmp_path / "copy.jsonl"
    shutil.copy(log_path, copy)
    _, checks, _ = verify_log(copy)
    assert checks["matches"] and checks["complete"]
