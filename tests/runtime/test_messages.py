"""Packets and key expressions: round trips, strict decoding, rejection reasons, fuzzing."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rhodec_mav.runtime import messages as msg

LIM = msg.Limits("m1", 2, (2, 2), (4, 4), 3)
KEYS = msg.Keys("m1")


def history(agent: int = 1, period: int = 1) -> msg.HistoryPacket:
    entries = (msg.HistoryEntry(3, 0, 2), msg.HistoryEntry(4, 1, None, "missed"), None)
    return msg.HistoryPacket("m1", agent, 7, period, 3 * period, 3 * period + 3, 1,
                             entries, 12.5)


def packets() -> list[msg.Packet]:
    return [
        history(),
        msg.StatusPacket("m1", 2, 0, 5, 1, 1, 3, "policy", 1.0),
        msg.StatusPacket("m1", 2, 1, 6, 1, 0, None, "missed", 1.0),
        msg.PolicyPacket("m1", 1, 3, 2, 6, 4, ((1,), (0, 1, 0, 1)), -7.1, 3.0),
        msg.GcsStatusPacket("m1", 4, 2, 10, {"1": {"alive": True}}, {"malformed": 1}),
        msg.GcsStatusPacket("m1", 5, 2, 10, {}, {}, log={"degraded": False, "pending": 0},
                            stalls={"count": 2, "skipped_s": 1.25, "longest_s": 1.5}),
    ]


def key_of(p: msg.Packet) -> str | None:
    return {"history": KEYS.history, "status": KEYS.status, "policy": KEYS.policy}.get(
        p.kind, lambda a: None)(p.agent)


@pytest.mark.parametrize("packet", packets(), ids=lambda p: p.kind)
def test_round_trip(packet):
    data = msg.encode(packet)
    assert msg.decode(data, LIM, expect=packet.kind, key=key_of(packet)) == packet


def test_keys():
    assert KEYS.history(2) == "rhodec/m1/agent/2/history"
    assert KEYS.policy(1) == "rhodec/m1/agent/1/policy"
    assert KEYS.alive(1) == "rhodec/m1/alive/1"
    assert KEYS.all_histories == "rhodec/m1/agent/*/history"
    assert KEYS.agent_of("rhodec/m1/agent/2/status", "status") == 2
    assert KEYS.agent_of("rhodec/m1/alive/2", "alive") == 2
    with pytest.raises(msg.PacketError):
        KEYS.agent_of("rhodec/m2/agent/2/status", "status")
    with pytest.raises(ValueError):
        msg.Keys("a/b")


def reason(payload: bytes | str, **kw) -> str:
    with pytest.raises(msg.PacketError) as exc:
        msg.decode(payload, LIM, **kw)
    return exc.value.reason


def mutate(packet: msg.Packet, **changes) -> bytes:
    d = json.loads(msg.encode(packet))
    for k, v in changes.items():
        if v is KeyError:
            del d[k]
        else:
            d[k] = v
    return json.dumps(d).encode()


def test_rejection_reasons():
    h = history()
    assert reason(b"\xff\xfe") == "malformed"
    assert reason(b"[1, 2]") == "malformed"
    assert reason(b"{") == "malformed"
    assert reason(mutate(h, mission="other")) == "wrong_mission"
    assert reason(mutate(h, agent=3)) == "unknown_agent"
    assert reason(mutate(h, agent=0)) == "unknown_agent"
    assert reason(mutate(h, schema_version=2)) == "version"
    assert reason(mutate(h, schema="x")) == "malformed"
    assert reason(mutate(h, extra=1)) == "malformed"
    assert reason(mutate(h, epoch=KeyError)) == "malformed"
    assert reason(mutate(h, seq=True)) == "malformed"
    assert reason(mutate(h, sent_at="NaN")) == "malformed"
    assert reason(b'{"schema": "rhodec-mav/runtime", "x": NaN}') == "malformed"
    assert reason(mutate(h, start_step=4, end_step=7)) == "malformed"  # not period·c
    assert reason(mutate(h, entries=[None, None])) == "malformed"
    bad_entry = json.loads(msg.encode(h))["entries"]
    bad_entry[0]["observation"] = 4
    assert reason(mutate(h, entries=bad_entry)) == "malformed"
    bad_entry[0]["observation"] = 1
    bad_entry[0]["step"] = 9
    assert reason(mutate(h, entries=bad_entry)) == "malformed"
    assert reason(msg.encode(h), key=KEYS.history(2)) == "key_mismatch"
    assert reason(msg.encode(h), expect="policy") == "malformed"
    p = packets()[3]
    assert reason(mutate(p, rules=[[1], [0, 1, 0]])) == "malformed"
    assert reason(mutate(p, rules=[[2]])) == "malformed"
    assert reason(mutate(p, n_observations=3)) == "malformed"
    assert reason(b" " * (msg.MAX_PACKET_BYTES + 1)) == "malformed"


def test_counter():
    c = msg.RejectCounter()
    c.add(msg.PacketError("malformed", "x"), "k")
    c.add(msg.PacketError("wrong_mission", "y"))
    assert c.total == 2 and c.counts["malformed"] == 1 and c.last == ["k: x", "y"]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_crash(data):
    try:
        msg.decode(data, LIM)
    except msg.PacketError:
        pass


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 70) | st.floats(allow_nan=False)
    | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4)
    | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(packets()), st.sampled_from(
    ["agent", "seq", "step", "epoch", "action", "observation", "rule", "entries", "rules",
     "period", "start_step", "end_step", "n_observations", "value", "agents", "rejected",
     "kind", "mission"]), json_values)
def test_mutated_fields_decode_or_reject(packet, field, value):
    d = json.loads(msg.encode(packet))
    d[field] = value
    try:
        out = msg.decode(json.dumps(d).encode(), LIM)
    except msg.PacketError:
        return
    assert out.kind in msg.KINDS  # accepted only as a well-formed packet


@pytest.mark.parametrize("stalls, why", [
    ([], "must be an object"),
    ({"version": 2, "count": 1, "skipped_s": 0.0, "longest_s": 0.0}, "version"),
    ({"version": 1, "count": -1, "skipped_s": 0.0, "longest_s": 0.0}, "count"),
    ({"version": 1, "count": 1, "skipped_s": float("nan"), "longest_s": 0.0}, "finite"),
    ({"version": 1, "count": 1, "skipped_s": -0.5, "longest_s": 0.0}, "≥ 0"),
    ({"version": 1, "count": 1, "skipped_s": 0.0}, "longest_s"),
    ({"version": 1, "count": 1, "skipped_s": 0.0, "longest_s": 0.0, "x": 1}, "x"),
])
def test_a_bad_stalls_field_is_refused(stalls, why):
    d = msg.GcsStatusPacket("m1", 4, 2, 10, {}, {}).to_json() | {"stalls": stalls}
    with pytest.raises(msg.PacketError, match=why):
        msg.decode(json.dumps(d), LIM, expect="gcs_status")


def test_the_status_command_says_the_stations_stalls():
    from rhodec_mav.cli.run import stalls_line

    assert stalls_line(None) is None
    assert stalls_line({"count": 0, "skipped_s": 0.0, "longest_s": 0.0}) is None
    assert stalls_line({"count": 2, "skipped_s": 1.25, "longest_s": 1.5}) == (
        "  ground station stalls: 2 (its process did not run; longest 1.50 s; 1.25 s not "
        "counted by its deadlines)")
