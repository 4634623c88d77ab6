"""Fuzz targets shared by ``tests/test_fuzz_*.py`` (about 2 000 cases in CI) and
``benchmarks/fuzz.py`` (≥ 100 000 cases).

Each target takes one fuzzed input and returns the name of the outcome (``"ok"`` or the clear
error class it raised). Anything else — another exception, or a case that takes longer than
:data:`CASE_SECONDS` of CPU time (a stall of the host does not count) — is a crash and raises
:class:`FuzzFailure`. The strategies mutate valid inputs (a packet of every kind, the paper's
mission file, the MADP example problems) as well as producing raw noise, so the fuzzer gets
past the first syntax check.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hypothesis import strategies as st

from rhodec_mav.domains.dpomdp import DPOMDPError, parse_dpomdp
from rhodec_mav.mission import MissionError, parse_mission
from rhodec_mav.model import ModelError
from rhodec_mav.runtime import messages as msg

REPO = Path(__file__).resolve().parents[1]
PROBLEMS = REPO.parent / "shared" / "problems"
#: A single case that takes longer than this, in CPU time of this process, is a hang (every
#: target computes: a hang burns CPU, and the host's stalls and other processes' load do not
#: count).
CASE_SECONDS = 2.0


class FuzzFailure(AssertionError):
    """A fuzz case crashed (an unexpected exception) or hung."""


def _timed(what: str, data: object, fn: Callable[[], str]) -> str:
    t0 = time.process_time()
    try:
        out = fn()
    except FuzzFailure:
        raise
    except Exception as exc:  # noqa: BLE001 - this is what the fuzzer looks for
        raise FuzzFailure(f"{what} crashed with {type(exc).__name__}: {exc} on {data!r:.300}"
                          ) from exc
    took = time.process_time() - t0
    if took > CASE_SECONDS:
        raise FuzzFailure(f"{what} took {took:.2f} s of CPU (> {CASE_SECONDS} s) on "
                          f"{data!r:.300}")
    return out


# ---- packets ---------------------------------------------------------------------------------

MISSION = "two_mav_tracking"
LIMITS = msg.Limits(MISSION, 2, (2, 2), (4, 4), 3)
LIMITS_LOOSE = msg.Limits(MISSION, 2)

VALID_PACKETS: list[msg.Packet] = [
    msg.HistoryPacket(MISSION, 1, 4, 2, 6, 9, 1, (
        msg.HistoryEntry(6, 0, 2), None, msg.HistoryEntry(8, 1, None, "missed")), 1.5),
    msg.StatusPacket(MISSION, 2, 7, 11, 3, 1, 3, "policy", 2.0),
    msg.PolicyPacket(MISSION, 1, 0, 2, 6, 4, ((1,), (0, 1, 0, 1),
                                             (0,) * 16), -5.25, 3.0),
    msg.GcsStatusPacket(MISSION, 3, 2, 10, {"1": {"alive": True}}, {"malformed": 1}),
    # the optional, versioned fields of the sector-tracking mission
    msg.HistoryPacket(MISSION, 2, 5, 2, 6, 9, 1, (
        msg.HistoryEntry(6, 0, 1), msg.HistoryEntry(7, 1, 0), None), 1.5, (
        msg.SensorReport(51.25, (0.1, 1.05)), msg.SensorReport(-20.5), None)),
    msg.PolicyPacket(MISSION, 2, 1, 2, 6, 4, ((1,), (0, 1, 0, 1), (0,) * 16), -5.25, 3.0,
                     (81.3, 66.3)),
]
KEYS = msg.Keys(MISSION)
KEY_CHOICES = [None, KEYS.history(1), KEYS.history(2), KEYS.status(1), KEYS.status(2),
               KEYS.policy(1), KEYS.policy(2), "rhodec/other/agent/1/status",
               "rhodec/two_mav_tracking/agent/x/policy", "garbage"]

_json_leaf = (st.none() | st.booleans() | st.integers(-(2**70), 2**70)
              | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=12))
json_values = st.recursive(_json_leaf, lambda kids: st.lists(kids, max_size=5)
                           | st.dictionaries(st.text(max_size=8), kids, max_size=5),
                           max_leaves=20)


@st.composite
def mutated_packet(draw: st.DrawFn) -> bytes:
    """A valid packet with fields replaced, deleted, added or nested values changed."""
    d: dict[str, Any] = json.loads(msg.encode(draw(st.sampled_from(VALID_PACKETS))))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["set", "del", "add", "entry", "rule", "sensor"]))
        keys = sorted(d)
        if op == "set" and keys:
            d[draw(st.sampled_from(keys))] = draw(json_values)
        elif op == "del" and keys:
            d.pop(draw(st.sampled_from(keys)))
        elif op == "add":
            d[draw(st.text(max_size=8))] = draw(json_values)
        elif op == "entry" and isinstance(d.get("entries"), list) and d["entries"]:
            j = draw(st.integers(0, len(d["entries"]) - 1))
            e = d["entries"][j]
            if isinstance(e, dict) and e:
                e[draw(st.sampled_from(sorted(e)))] = draw(json_values)
            else:
                d["entries"][j] = draw(json_values)
        elif op == "rule" and isinstance(d.get("rules"), list) and d["rules"]:
            t = draw(st.integers(0, len(d["rules"]) - 1))
            d["rules"][t] = draw(json_values)
        elif op == "sensor":  # inside the optional detections / gimbal objects
            for name in ("detections", "gimbal"):
                f = d.get(name)
                if isinstance(f, dict) and f:
                    key = draw(st.sampled_from(sorted(f)))
                    v = f[key]
                    if isinstance(v, list) and v and draw(st.booleans()):
                        j = draw(st.integers(0, len(v) - 1))
                        if isinstance(v[j], dict) and v[j] and draw(st.booleans()):
                            v[j][draw(st.sampled_from(sorted(v[j])))] = draw(json_values)
                        else:
                            v[j] = draw(json_values)
                    else:
                        f[key] = draw(json_values)
    text = json.dumps(d)
    if draw(st.booleans()):
        return text.encode()
    # byte-level damage on top: truncation, a flipped byte, a huge number, NaN
    raw = bytearray(text.encode())
    how = draw(st.sampled_from(["cut", "flip", "nan", "big", "deep"]))
    if how == "cut" and raw:
        raw = raw[: draw(st.integers(0, len(raw) - 1))]
    elif how == "flip" and raw:
        raw[draw(st.integers(0, len(raw) - 1))] = draw(st.integers(0, 255))
    elif how == "nan":
        raw = raw.replace(b'"sent_at":', b'"sent_at":NaN,"x":', 1)
    elif how == "big":
        raw = raw.replace(b'"seq":', b'"seq":1' + b"0" * 5000 + b',"y":', 1)
    else:
        raw = b"[" * 100_000 + raw
    return bytes(raw)


packet_inputs = (st.binary(max_size=300) | mutated_packet()
                 | st.builds(lambda v: json.dumps(v).encode(), json_values))


def decode_target(data: bytes, key: str | None, loose: bool) -> str:
    """``messages.decode``: a packet or :class:`PacketError`, nothing else, in bounded time."""

    def run() -> str:
        try:
            pkt = msg.decode(data, LIMITS_LOOSE if loose else LIMITS, key=key)
        except msg.PacketError as err:
            if err.reason not in msg.REJECT_REASONS or not str(err):
                raise FuzzFailure(f"PacketError without a reason or message: {err!r}") from None
            return f"PacketError:{err.reason}"
        # what was accepted must survive a round trip unchanged
        again = msg.decode(msg.encode(pkt), LIMITS_LOOSE if loose else LIMITS)
        if again.to_json() != pkt.to_json():
            raise FuzzFailure(f"round trip changed the packet: {pkt} -> {again}")
        return "ok"

    return _timed("messages.decode", data, run)


# ---- mission TOML -------------------------------------------------------------------------------

MISSION_TEXT = (REPO / "missions" / "two_mav_tracking.toml").read_text()
MISSION_LINES = MISSION_TEXT.splitlines()

_toml_values = st.sampled_from([
    "0", "-1", "1e309", "-1e309", "nan", "inf", "1e-300", "3", "100000000000", "true",
    '"ring"', '"line"', '"x"', "[]", "[0, 3]", "[[0.6, 0.3]]", "[[0, 0], [0, 0]]", "{}",
    '"bogus"', "[1, 2, 3, 4, 5]", "0.5", "2.0", "-0.0", "[[1e-300, 1e-300], [1e-300, 1e300]]",
    "1979-05-27", '"' + "a" * 300 + '"', "[0, 0, 0, 0, 0, 0, 0, 0, 0]",
])


@st.composite
def mutated_mission(draw: st.DrawFn) -> str:
    """The paper's mission with values replaced, lines deleted, duplicated or garbled."""
    lines = list(MISSION_LINES)
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        line = lines[i]
        op = draw(st.sampled_from(["value", "delete", "dup", "text", "key"]))
        if op == "value" and "=" in line:
            k = line.split("=", 1)[0]
            lines[i] = f"{k}= {draw(_toml_values)}"
        elif op == "delete":
            del lines[i]
        elif op == "dup":
            lines.insert(i, line)
        elif op == "key" and "=" in line:
            lines[i] = f"{draw(st.from_regex(r'[a-z_]{1,12}', fullmatch=True))} =" \
                       f"{line.split('=', 1)[1]}"
        else:
            lines[i] = draw(st.text(max_size=40))
    return "\n".join(lines)


mission_inputs = mutated_mission() | st.text(max_size=200)

_MISSION_ERRORS = (MissionError,)


def mission_target(text: str, base: Path) -> str:
    """``mission.parse_mission``: a mission or one-line :class:`MissionError`."""

    def run() -> str:
        try:
            m = parse_mission(text, source="fuzz.toml", base=base)
        except _MISSION_ERRORS as exc:
            if "\n" in str(exc).strip() and "invalid TOML" not in str(exc):
                raise FuzzFailure(f"multi-line MissionError: {exc}") from None
            return type(exc).__name__
        # a mission that loads must be usable: the model is valid and c fits the horizon
        if not 1 <= m.communication_period <= m.horizon:
            raise FuzzFailure(f"accepted c = {m.communication_period}, h = {m.horizon}")
        return "ok"

    return _timed("mission.parse_mission", text, run)


# ---- .dpomdp ---------------------------------------------------------------------------------

def _dpomdp_texts() -> list[str]:
    """Seed texts: MADP's own files where ../shared is present, else generated ones."""
    files = [PROBLEMS / f for f in ("dectiger.dpomdp", "example.dpomdp", "2generals.dpomdp")]
    texts = [f.read_text() for f in files if f.exists()]
    if not texts:
        from rhodec_mav.domains.benchmarks import benchmark_model
        from rhodec_mav.domains.dpomdp import dumps_dpomdp

        texts = [dumps_dpomdp(benchmark_model(n)) for n in ("dectiger", "2generals")]
    return texts


DPOMDP_TEXTS = _dpomdp_texts()
_tokens = st.sampled_from([
    "0", "1", "2", "-1", "1e-300", "1e300", "nan", "inf", "0.5", "*", ":", "uniform",
    "identity", "999999999999", "1e9", "states:", "agents:", "T:", "O:", "R:", "start:",
    "discount:", "values:", "reward", "cost", "actions:", "observations:", "-", "x", "",
    "\t", "include:", "exclude:",
])


@st.composite
def mutated_dpomdp(draw: st.DrawFn) -> str:
    """A MADP example problem with tokens replaced, lines deleted, duplicated or cut."""
    text = draw(st.sampled_from(DPOMDP_TEXTS)) if DPOMDP_TEXTS else "agents: 1\n"
    lines = [x for x in text.splitlines() if x.strip() and not x.lstrip().startswith("#")]
    for _ in range(draw(st.integers(1, 5))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["token", "delete", "dup", "cut", "append"]))
        toks = lines[i].split()
        if op == "token" and toks:
            toks[draw(st.integers(0, len(toks) - 1))] = draw(_tokens)
            lines[i] = " ".join(toks)
        elif op == "delete":
            del lines[i]
            if not lines:
                lines = [""]
        elif op == "dup":
            lines.insert(i, lines[i])
        elif op == "cut":
            lines = lines[: i + 1]
        else:
            lines[i] = lines[i] + " " + draw(_tokens)
    return "\n".join(lines) + "\n"


dpomdp_inputs = mutated_dpomdp() | st.text(max_size=200)


def dpomdp_target(text: str) -> str:
    """``parse_dpomdp(...).to_model()``: a model or :class:`DPOMDPError` naming the line."""

    def run() -> str:
        try:
            model = parse_dpomdp(text, "fuzz.dpomdp").to_model()
        except DPOMDPError as exc:
            if not str(exc).startswith("fuzz.dpomdp"):
                raise FuzzFailure(f"DPOMDPError does not name the file: {exc}") from None
            return "DPOMDPError"
        except ModelError as exc:
            raise FuzzFailure(f"ModelError escaped the parser: {exc}") from None
        if not all(math.isfinite(float(x)) for x in model.b0):
            raise FuzzFailure("accepted a non-finite b0")
        return "ok"

    return _timed("dpomdp.parse", text, run)
