"""The optional, versioned packet fields of the sector-tracking mission (issue #7): a history's
sensor reports (gimbal yaw, detection position) and a policy's gimbal yaw per action — round
trips, old packets without them unchanged and valid, every malformed variant rejected with its
reason."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from rhodec_mav.runtime import messages as msg

# ---- packets ------------------------------------------------------------------------------------

LIM = msg.Limits("sector_tracking", 2, (5, 5), (2, 2), 3)


def _history(detections):
    entries = (msg.HistoryEntry(3, 2, 1), msg.HistoryEntry(4, 0, 0),
               msg.HistoryEntry(5, 4, None, "missed"))
    return msg.HistoryPacket("sector_tracking", 1, 9, 1, 3, 6, 1, entries, 1.5, detections)


def test_history_detections_field_round_trips_and_old_packets_stay_valid():
    reports = (msg.SensorReport(51.25, (0.1, 1.05)), msg.SensorReport(-20.0), None)
    pkt = _history(reports)
    again = msg.decode(msg.encode(pkt), LIM, key="rhodec/sector_tracking/agent/1/history")
    assert again == pkt and again.detections == reports
    d = json.loads(msg.encode(pkt))
    assert d["detections"]["version"] == msg.SENSOR_FIELD_VERSION
    old = _history(None)
    raw = msg.encode(old)
    assert b"detections" not in raw  # what a mission without sensor reports sends: unchanged
    assert msg.decode(raw, LIM).detections is None


@pytest.mark.parametrize(("change", "reason"), [
    (lambda d: d["detections"].update(version=2), "version"),
    (lambda d: d["detections"].update(version=True), "version"),
    (lambda d: d["detections"].update(extra=1), "malformed"),
    (lambda d: d["detections"].pop("reports"), "malformed"),
    (lambda d: d["detections"]["reports"].pop(), "malformed"),
    (lambda d: d["detections"]["reports"][0].update(point=[0.1]), "malformed"),
    (lambda d: d["detections"]["reports"][0].update(point=[0.1, 1e9]), "malformed"),
    (lambda d: d["detections"]["reports"][0].update(yaw_deg="51"), "malformed"),
    (lambda d: d["detections"]["reports"][0].update(quality=1), "malformed"),
    # a point for the entry without an observation, a report for an unknown entry
    (lambda d: d["detections"]["reports"].__setitem__(2, {"yaw_deg": 1.0, "point": [0, 1]}),
     "malformed"),
    (lambda d: d["entries"].__setitem__(0, None), "malformed"),
    (lambda d: d.update(detections=[]), "malformed"),
])
def test_history_detections_field_is_strict(change, reason):
    d = json.loads(msg.encode(_history((msg.SensorReport(51.25, (0.1, 1.05)), None, None))))
    change(d)
    with pytest.raises(msg.PacketError) as err:
        msg.decode(json.dumps(d), LIM)
    assert err.value.reason == reason


def test_policy_gimbal_field_round_trips_and_is_strict():
    rules = ((2,), (1, 3), (0, 1, 2, 3))
    pkt = msg.PolicyPacket("sector_tracking", 2, 0, 1, 3, 2, rules, -4.0, 2.0,
                           (-21.3, -36.3, -51.3, -66.3, -81.3))
    assert msg.decode(msg.encode(pkt), LIM) == pkt
    assert b"gimbal" not in msg.encode(replace(pkt, gimbal_yaw_deg=None))
    d = json.loads(msg.encode(pkt))
    for change, reason in [(lambda g: g.update(version=0), "version"),
                           (lambda g: g["yaw_deg"].pop(), "malformed"),
                           (lambda g: g["yaw_deg"].__setitem__(0, 1e4), "malformed"),
                           (lambda g: g.update(pitch_deg=[0] * 5), "malformed")]:
        bad = json.loads(json.dumps(d))
        change(bad["gimbal"])
        with pytest.raises(msg.PacketError) as err:
            msg.decode(json.dumps(bad), LIM)
        assert err.value.reason == reason
