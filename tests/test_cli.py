import json
import subprocess
import sys
from pathlib import Path

import pytest

from rhodec_mav.cli.main import main

REPO = Path(__file__).resolve().parents[1]
MISSION = str(REPO / "missions" / "two_mav_tracking.toml")


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_solve_json_value_is_the_optimal_value(capsys):
    code, out, _ = run(capsys, "solve", MISSION, "--json")
    data = json.loads(out)
    assert code == 0 and abs(data["value"] - (-7.159871)) < 1e-6
    assert data["objective"] == "paper" and data["optimal"] and data["policy"]["horizon"] == 3


def test_solve_options_change_the_problem(capsys):
    code, out, _ = run(capsys, "solve", MISSION, "--json", "--horizon", "2")
    assert code == 0 and abs(json.loads(out)["value"] - (-5.267424)) < 1e-6
    code, out, _ = run(
        capsys, "solve", "dectiger", "--horizon", "3", "--json"
    )
    assert abs(json.loads(out)["value"] - 5.1908125) < 1e-6
    code, out, _ = run(
        capsys,
        "solve",
        "recycling",
        "--horizon",
        "3",
        "--discount",
        "1",
        "--json",
    )
    assert abs(json.loads(out)["value"] - 10.660125) < 1e-6
    code, out, _ = run(
        capsys,
        "solve",
        MISSION,
        "--json",
        "--belief",
        "0,0,0,0,0.25,0.25,0.25,0.25",
        "--horizon",
        "1",
    )
    assert abs(json.loads(out)["value"] - (-2.0)) < 1e-9  # hostile known: entropy 2 bits


def test_solve_text_and_evaluate_round_trip(capsys, tmp_path):
    pol = tmp_path / "p.json"
    code, out, _ = run(capsys, "solve", MISSION, "--policy-out", str(pol))
    assert code == 0 and "value       -7.159870519" in out and "agent 2:" in out
    code, out, _ = run(capsys, "evaluate", MISSION, str(pol), "--json", "--episodes", "200")
    data = json.loads(out)
    assert code == 0 and abs(data["value"] + 7.159871) < 1e-6 and "monte_carlo_mean" in data


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["solve", "missing.toml"], "missing.toml: no such mission file"),
        (["solve", MISSION, "--belief", "0.5,0.5"], "--belief has 2 entries, expected 8"),
        (["solve", MISSION, "--belief", "a,b"], "--belief: expected 'uniform'"),
        (["solve", MISSION, "--horizon", "0"], "horizon must be an integer ≥ 1"),
        (["solve", "policy.txt"], "expected a .toml mission file, a .dpomdp file"),
        (["solve", MISSION, "--discount", "2"], "discount must be in (0, 1]"),
        (["solve", "fireFighting_99_3_3"], "fireFighting_99_3_3: agents, houses and fire "
         "levels must be at most 64, got 99_3_3"),
        (["solve", "fireFighting_9_9_9"], "fireFighting_9_9_9: fire fighting with 387420489 "
         "states and 387420489 joint actions is too big"),
        (["solve", "fireFightingGraph_2_4_3"], "fireFightingGraph_2_4_3: the graph variant "
         "has n_houses = n_agents + 1 = 3, got 4"),
        (["solve", "fireFighting_2_3"], "or a generated problem (boxPushing, "
         "fireFighting_N_H_F[_pos], fireFightingGraph_N_H_F)"),
    ],
)
def test_user_mistakes_are_one_line_errors(capsys, argv, msg):
    code, _, err = run(capsys, *argv)
    assert code == 2 and msg in err and "Traceback" not in err


def test_generated_problems_are_solved_and_exported_by_their_madp_names(capsys, tmp_path):
    """boxPushing and the fire-fighting family are built in code by name; the exported file
    reads back to the same optimum (MADP's published values: domains/box_pushing.py,
    tests/test_fire_fighting.py)."""
    code, out, _ = run(capsys, "solve", "boxPushing", "--horizon", "3", "--json")
    data = json.loads(out)
    assert code == 0 and data["model"].startswith("boxPushing") and data["optimal"]
    assert abs(data["value"] - 66.081) < 1e-9
    values = {}
    for name in ("fireFighting_2_3_3", "FIREFIGHTING_2_3_3_POS"):
        code, out, _ = run(capsys, "solve", name, "--horizon", "2", "--json")
        values[name] = json.loads(out)["value"]
        assert code == 0
    assert abs(values["fireFighting_2_3_3"] - (-4.383579259)) < 1e-8
    assert abs(values["FIREFIGHTING_2_3_3_POS"] - values["fireFighting_2_3_3"]) < 1e-9
    f = tmp_path / "ff.dpomdp"
    code, out, _ = run(capsys, "export", "fireFighting_2_3_3", str(f))
    assert code == 0 and "27 states" in out
    code, out, _ = run(capsys, "solve", str(f), "--horizon", "2", "--json")
    assert code == 0 and abs(json.loads(out)["value"] - values["fireFighting_2_3_3"]) < 1e-9


def test_generated_names_parse_to_their_madp_names():
    from rhodec_mav.domains.benchmark_index import generated_spec

    spec = generated_spec("firefightinggraph_2_3_3")
    assert spec is not None and spec.name == "fireFightingGraph_2_3_3" and spec.sizes == (2, 3, 3)
    assert spec.flags == {"positions": False, "graph": True}
    assert generated_spec(" boxpushing_SZ ").flags == {"reading": "sz"}
    assert generated_spec("fireFighting_2_3_3_pos").name == "fireFighting_2_3_3_pos"
    for other in ("fireFighting_2_3", "fireFighting_2_3_3_x", "boxPushing2", "dectiger", "",
                  "fireFighting_-1_3_3", "fireFighting_1_1_1234567"):
        assert generated_spec(other) is None


def test_evaluate_rejects_a_bad_policy_file(capsys, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema": "rhodec-mav/policy", "schema_version": 1, "agents": 3}')
    code, _, err = run(capsys, "evaluate", MISSION, str(bad))
    assert code == 2 and "field 'agents' must be a non-empty list" in err


def test_console_script_help_runs():
    out = subprocess.run(
        [sys.executable, "-m", "rhodec_mav.cli.main", "solve", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0 and "--belief" in out.stdout and "--json" in out.stdout


def test_stdout_closed_by_its_reader_is_a_quiet_exit_not_a_traceback():
    """``rhodec-gcs solve ... | head -c 10``: the reader goes away before the JSON is written;
    the command ends as a SIGPIPE'd command would (141), with nothing on stderr."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rhodec_mav.cli.main", "solve", "dectiger", "--horizon", "2",
         "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    proc.stdout.close()  # before the child writes: its write fails with EPIPE
    try:
        err = proc.stderr.read()
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 141
    assert b"Traceback" not in err and err == b""
