from pathlib import Path

import pytest

from rhodec_mav.mission import MissionError, load_mission, parse_mission

REPO = Path(__file__).resolve().parents[1]
MISSION = REPO / "missions" / "two_mav_tracking.toml"


def test_paper_mission_loads_with_paper_settings():
    m = load_mission(MISSION)
    assert (m.horizon, m.communication_period, m.objective.value, m.fallback) == (
        3,
        3,
        "paper",
        "cameras_only",
    )
    assert m.model.n_agents == 2 and m.model.alpha == 1.0 and m.steps == 51
    assert m.runtime["step_period"] == 1.0


def edit(replace: str, by: str) -> str:
    text = MISSION.read_text()
    assert replace in text
    return text.replace(replace, by, 1)


@pytest.mark.parametrize(
    "old, new, msg",
    [
        (
            "communication_period = 3",
            "communication_period = 4",
            r"mission.communication_period: c = 4 must satisfy",
        ),
        ("horizon = 3 ", "horizon = 'three' ", r"mission.horizon: expected an integer"),
        ("seed = 0", "seed = 0\nspeed = 3", r"mission.speed: unknown key"),
        ('topology = "ring"', 'topology = "torus"', r"topology must be 'ring' or 'line'"),
        ("radar_cost = 0.1", "radar_costs = 0.1", r"domain.radar_costs: unknown parameter"),
        ('objective = "paper"', 'objective = "later"', r"mission.objective"),
        ('fallback = "cameras_only"', 'fallback = "hover"', r"mission.fallback: expected one of"),
        ('heuristic = "auto"', 'heuristic = "magic"', r"planner.heuristic"),
        ("step_period = 1.0", "step_period = -1.0", r"runtime.step_period: expected a number ≥ 0"),
        ("step_period = 1.0", "step_periods = 1.0", r"runtime.step_periods: unknown key"),
        ('kind = "mav_tracking"', 'kind = "submarine"', r"domain.kind: expected one of"),
        ("[planner]", "[planer]", r"planer: unknown table"),
        ("p_stay = [0.85, 0.6]", "p_stay = [0.85, 0.6", r"invalid TOML"),
    ],
)
def test_errors_name_the_key(old, new, msg):
    with pytest.raises(MissionError, match=msg) as info:
        parse_mission(edit(old, new), source="m.toml", base=MISSION.parent)
    assert str(info.value).startswith("m.toml: ")


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(MissionError, match="no such mission file"):
        load_mission(tmp_path / "nope.toml")


def test_dpomdp_domain_kind(tmp_path):
    from rhodec_mav.domains.benchmarks import benchmark_model
    from rhodec_mav.domains.dpomdp import write_dpomdp

    write_dpomdp(benchmark_model("dectiger"), tmp_path / "dectiger.dpomdp")
    text = (
        '[mission]\nname = "tiger"\nhorizon = 2\nfallback = "first_action"\n'
        f'[domain]\nkind = "dpomdp"\nfile = "{tmp_path / "dectiger.dpomdp"}"\n'
    )
    m = parse_mission(text, source="t.toml", base=tmp_path)
    assert m.model.n_states == 2 and m.horizon == 2
    with pytest.raises(MissionError, match="mission.fallback: heuristic policies need"):
        parse_mission(
            text.replace('"first_action"', '"cameras_only"'), source="t.toml", base=tmp_path
        )
