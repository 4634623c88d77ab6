"""A full 51-step mission (the paper's) with 10 % zenoh and MAVLink loss and delays up to 2
step periods completes and replays (issue #8); the 30 % and 50 % 51-step runs with the reward
table are in ``benchmarks/soak.py --loss-table``."""

from __future__ import annotations

import pytest

from tests.e2e.test_loss_and_delay import lossy_run


@pytest.mark.slow
def test_51_steps_with_ten_percent_loss(procs, tmp_path):
    run, summary, truth, rules = lossy_run(procs, tmp_path, 0.1, 51)
    assert rules["policy"] >= 30  # most of the mission still runs on planned policies
    assert len(run.records()) > 0 and truth["steps"] == 51
