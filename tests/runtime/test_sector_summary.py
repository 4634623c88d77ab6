"""Issue #14, item 4: the sector mission's summary shows its own figures and no radar lines, and
an agent's deliberate history re-sends are counted as re-sends, not as late packets."""

from __future__ import annotations

import json

from rhodec_mav.runtime.summary import count_resends, format_summary


def _history(seq: int, agent: int, period: int, obs: int) -> dict:
    pkt = {"kind": "history", "agent": agent, "period": period,
           "entries": [{"step": 3 * period, "action": 0, "observation": obs, "rule": "policy"}]}
    return {"seq": seq, "t": 0.0, "kind": "packet", "accepted": True,
            "key": f"rhodec/m/agent/{agent}/history", "packet": json.dumps(pkt)}


def test_a_late_copy_of_an_accepted_history_is_a_resend_and_a_changed_one_is_late(tmp_path):
    recs = [
        {"seq": 0, "t": 0.0, "kind": "header"},
        _history(1, 1, 0, 1),
        _history(2, 2, 0, 0),
        _history(3, 1, 0, 1),   # the same entries again: a re-send
        {"seq": 4, "t": 0.0, "kind": "late", "packet_seq": 3, "why": "history of a closed period"},
        _history(5, 2, 0, 1),   # different entries for a closed period: really late
        {"seq": 6, "t": 0.0, "kind": "late", "packet_seq": 5, "why": "history of a closed period"},
        {"seq": 7, "t": 0.0, "kind": "late", "packet_seq": 99, "why": "status of a closed step"},
    ]
    path = tmp_path / "log.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert count_resends(path) == 1


def _summary(model: dict | None) -> dict:
    s = {"mission": "m", "steps": 9, "c": 3, "seed": 0, "objective": "each_step_and_final",
         "total_reward": -1.0, "expected_reward": 0.0, "mean_entropy_bits": 1.0,
         "final_entropy_bits": 1.0, "radar_uses": [0, 0], "interference_steps": 0,
         "policy_steps": 9, "fallback_steps": 0, "solves": 3, "solve_ms_median": 1.0,
         "solve_ms_p95": 2.0, "solve_ms_max": 3.0, "latency_ms_median": 1.0,
         "latency_ms_p95": 1.0, "latency_excl_solve_ms_median": 0.0,
         "latency_excl_solve_ms_p95": 0.0, "marginalised_periods": [], "rejected": {},
         "late_packets": 1, "resent_packets": 4}
    if model is not None:
        s["model"] = model
    return s


def test_the_sector_summary_has_its_kf_lines_and_no_radar_lines():
    kf_line = "  sector KF (steps 1..9): mean position entropy -2.000 nats"
    text = format_summary(_summary({"kind": "sector_tracking", "lines": [kf_line]}))
    assert kf_line in text.splitlines()
    assert "radar" not in text and "total reward" not in text
    assert "late packets: 1; re-sent histories (deliberate, not late): 4" in text
    other = format_summary(_summary(None))
    assert "radar uses per MAV" in other and "late packets: 1" in other
