"""A researcher's first hour: names, policy records, state order, --lenient, export."""

import json
import re

import pytest

from rhodec_mav.cli.main import main
from rhodec_mav.domains.benchmarks import benchmark_model
from rhodec_mav.domains.dpomdp import read_dpomdp
from rhodec_mav.mission import load_mission
from rhodec_mav.model import model_hash
from tests.conftest import REPO

MISSION = str(REPO / "missions" / "two_mav_tracking.toml")


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def value_of(text: str) -> float:
    return float(re.search(r"^value\s+(-?[0-9.]+)", text, re.M).group(1))


def test_solve_final_then_evaluate_gives_the_same_value(capsys, tmp_path):
    pol = tmp_path / "p.json"
    code, out, _ = run(capsys, "solve", MISSION, "--objective", "final", "--policy-out", str(pol))
    assert code == 0
    solved = value_of(out)
    assert solved == pytest.approx(-1.957951094, abs=1e-9)
    record = json.loads(pol.read_text())["planned_for"]
    assert record["objective"] == "final" and record["horizon"] == 3
    assert record["alpha"] == 1.0 and record["uncertainty"] == "entropy"
    assert record["model_hash"] == model_hash(load_mission(MISSION).model)
    code, out, err = run(capsys, "evaluate", MISSION, str(pol))
    assert code == 0 and err == ""
    assert value_of(out) == pytest.approx(solved, abs=1e-9) and "objective final" in out
    # an explicit option still wins over the record
    code, out, _ = run(capsys, "evaluate", MISSION, str(pol), "--objective", "paper")
    assert code == 0 and "objective paper" in out and value_of(out) < -7


def test_a_policy_planned_for_another_model_is_refused(capsys, tmp_path):
    pol = tmp_path / "p.json"
    assert run(capsys, "solve", MISSION, "--policy-out", str(pol))[0] == 0
    # same sizes (2 agents, 8 states, 2x2 actions, 4x4 observations), other parameters
    other = tmp_path / "other.toml"
    text = (REPO / "missions" / "two_mav_tracking.toml").read_text()
    text, n = re.subn(r"(?m)^topology = \"ring\"", 'topology = "line"', text)
    assert n == 1
    other.write_text(text)
    code, out, err = run(capsys, "evaluate", str(other), str(pol))
    assert code == 2 and out == ""
    assert "planned for another model" in err and len(err.strip().splitlines()) == 1
    code, _, err = run(capsys, "evaluate", "dectiger", str(pol))
    assert code == 2 and "planned for another model" in err


def test_an_old_policy_file_is_evaluated_with_the_targets_settings(capsys, tmp_path):
    pol = tmp_path / "p.json"
    run(capsys, "solve", MISSION, "--objective", "final", "--policy-out", str(pol))
    data = json.loads(pol.read_text())
    del data["planned_for"]
    pol.write_text(json.dumps(data))
    code, out, err = run(capsys, "evaluate", MISSION, str(pol))
    assert code == 0 and "records no planning settings" in err
    assert "objective paper" in out  # the mission's, as before the record existed


def test_solve_by_benchmark_name_and_state_order(capsys):
    code, out, _ = run(capsys, "solve", "dectiger", "--horizon", "4")
    assert code == 0 and value_of(out) == pytest.approx(4.802755156249994, abs=1e-6)
    assert "states      0=tiger-left 1=tiger-right" in out
    code, out, _ = run(capsys, "solve", "two_mav_tracking", "--json", "--horizon", "1")
    data = json.loads(out)
    assert data["state_names"][4] == "l1-hostile" and len(data["state_names"]) == 8


def test_belief_by_state_names_equals_the_vector(capsys):
    named = "l1-hostile=0.25,l2-hostile=0.25,l3-hostile=0.25,l4-hostile=0.25"
    a = json.loads(run(capsys, "solve", MISSION, "--json", "--horizon", "1", "--belief", named)[1])
    vec = "0,0,0,0,0.25,0.25,0.25,0.25"
    b = json.loads(run(capsys, "solve", MISSION, "--json", "--horizon", "1", "--belief", vec)[1])
    assert a["value"] == b["value"] == pytest.approx(-2.0, abs=1e-9)
    code, _, err = run(capsys, "solve", MISSION, "--belief", "l9-hostile=1")
    assert code == 2 and "not name=p with a state name (states: l1-neutral" in err
    code, _, err = run(capsys, "solve", MISSION, "--belief", "l1-hostile=0.5")
    assert code == 2 and "sums to 0.5" in err


def test_unknown_target_names_what_is_known(capsys):
    code, _, err = run(capsys, "solve", "nosuch")
    assert code == 2 and "two_mav_tracking" in err and "dectiger" in err


def test_lenient_reads_out_of_range_entries_with_a_warning_per_line(capsys, tmp_path):
    text = benchmark_model("dectiger").replace(discount=1.0)
    from rhodec_mav.domains.dpomdp import dumps_dpomdp

    f = tmp_path / "bad.dpomdp"
    f.write_text(
        dumps_dpomdp(text)
        + "R: listen listen : 7 : * : * : 5\nT: 2 4 : 0 : 0 : 1\n"  # two out-of-range lines
    )
    code, _, err = run(capsys, "solve", str(f), "--horizon", "2")
    assert code == 2 and "--lenient skips such entries" in err
    code, out, err = run(capsys, "solve", str(f), "--horizon", "2", "--lenient")
    assert code == 0 and value_of(out) == pytest.approx(-4.0, abs=1e-9)
    warnings = [ln for ln in err.splitlines() if "warning" in ln.lower()]
    assert len(warnings) == 2 and all("entry skipped" in w for w in warnings)


def test_export_writes_the_alpha_zero_part_for_madp(capsys, tmp_path):
    out_file = tmp_path / "mav.dpomdp"
    code, out, err = run(capsys, "export", MISSION, str(out_file))
    assert code == 0 and "wrote" in out and "alpha = 0 part" in err
    back = read_dpomdp(out_file)
    model = load_mission(MISSION).model
    assert model_hash(back) == model_hash(model)
    assert back.state_names == model.state_names and back.alpha == 0.0
    solved = json.loads(run(capsys, "solve", str(out_file), "--json", "--horizon", "2")[1])
    direct = json.loads(
        run(capsys, "solve", MISSION, "--json", "--horizon", "2", "--alpha", "0")[1]
    )
    assert solved["value"] == pytest.approx(direct["value"], abs=1e-12)
    code, _, err = run(capsys, "export", "dectiger", str(tmp_path / "no" / "x.dpomdp"))
    assert code == 2 and "Traceback" not in err


def test_version(capsys):
    from rhodec_mav import __version__

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"rhodec-gcs {__version__}"


def test_solve_help_lists_the_names(capsys):
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for name in ("two_mav_tracking", "sector_tracking", "dectiger", "GridSmall", "2generals"):
        assert name in out
