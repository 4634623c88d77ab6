"""Package conventions, package data, and the extras a base install does without."""

import subprocess
import sys
import tomllib

import pytest

import rhodec_mav
from rhodec_mav.extras import EXTRAS, MissingExtra, require_extra
from rhodec_mav.mission import load_mission, resolve_mission
from rhodec_mav.missions import MISSIONS_DIR, mission_names
from tests.conftest import REPO

PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())

#: Runs the rest of ``-c`` code with the optional packages made unimportable, as in a venv
#: with only the base install.
BLOCKER = """
import sys
BLOCKED = {"matplotlib", "filterpy", "mavsdk", "scipy", "cryptography", "dask", "distributed"}
class Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None
sys.meta_path.insert(0, Blocker())
"""


def python(code: str, *, cwd=None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", BLOCKER + code],
        capture_output=True, text=True, timeout=timeout, cwd=cwd,
    )  # fmt: skip


def test_public_api_is_complete_and_lazy():
    names = set(rhodec_mav.__all__)
    assert {"RhoDecPOMDP", "solve", "MAAStar", "BruteForce", "Solution", "JointPolicy",
            "load_mission", "benchmark_model", "__version__"} <= names  # fmt: skip
    for name in names:
        assert getattr(rhodec_mav, name) is not None
    assert rhodec_mav.__version__ == PYPROJECT["project"]["version"]
    out = python("import rhodec_mav; print(sorted(m for m in sys.modules if 'numpy' in m))")
    assert out.returncode == 0 and out.stdout.strip() == "[]"  # nothing heavy at import


def test_python_dash_m_is_the_ground_station_cli():
    out = subprocess.run(
        [sys.executable, "-m", "rhodec_mav", "--version"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 0 and out.stdout.strip() == f"rhodec-gcs {rhodec_mav.__version__}"


def test_py_typed_license_and_package_data_are_declared():
    assert (REPO / "rhodec_mav" / "py.typed").exists()
    assert PYPROJECT["project"]["license"]["text"] == "MIT"
    assert (REPO / "LICENSE").read_text().startswith("MIT License")
    data = PYPROJECT["tool"]["setuptools"]["package-data"]
    assert "py.typed" in data["rhodec_mav"] and "*.toml" in data["rhodec_mav.missions"]
    assert "*.tsv" in data["rhodec_mav.domains"]


def test_missions_are_found_by_name_from_anywhere(tmp_path, monkeypatch):
    assert {"two_mav_tracking", "sector_tracking"} <= set(mission_names())
    monkeypatch.chdir(tmp_path)  # no missions/ here
    for spelling in ("two_mav_tracking", "two_mav_tracking.toml",
                     "missions/two_mav_tracking.toml"):  # fmt: skip
        assert resolve_mission(spelling) == MISSIONS_DIR / "two_mav_tracking.toml"
        assert load_mission(spelling).horizon == 3
    assert (REPO / "missions" / "two_mav_tracking.toml").resolve() == (
        MISSIONS_DIR / "two_mav_tracking.toml"
    )


def test_extras_match_pyproject():
    extras = PYPROJECT["project"]["optional-dependencies"]
    base = " ".join(PYPROJECT["project"]["dependencies"])
    for extra, modules in EXTRAS.items():
        assert extra in extras
        for module in modules:
            assert module not in base
    assert {"numpy", "pymavlink", "pyserial", "eclipse-zenoh"} == {
        d.split(">")[0].split("<")[0].split("=")[0] for d in PYPROJECT["project"]["dependencies"]
    }
    assert extras["all"] == ["rhodec-mav[mavsdk,gcs,experiments,secure,dask]"]


def test_require_extra_names_the_extra():
    assert require_extra("experiments", "json").__name__ == "json"
    with pytest.raises(MissingExtra, match=r"the 'gcs' extra .*pip install 'rhodec-mav\[gcs\]'"):
        require_extra("gcs", "no_such_module_xyz")


def test_base_commands_run_without_the_extras():
    out = python(
        "from rhodec_mav.runtime.agent_cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit as e:\n    assert e.code == 0\n"
        "from rhodec_mav.cli.main import main as gcs\n"
        "assert gcs(['solve', 'dectiger', '--horizon', '2']) == 0\n"
        "assert not BLOCKED & set(m.split('.')[0] for m in sys.modules)\n"
    )
    assert out.returncode == 0, out.stderr
    assert "usage: rhodec-agent" in out.stdout and "value       -4.000000000" in out.stdout


@pytest.mark.parametrize(
    "argv, extra",
    [(["experiment", "fig2"], "experiments"), (["experiment", "table2"], "experiments"),
     (["experiment", "sectors"], "gcs")],
)  # fmt: skip
def test_a_command_whose_extra_is_missing_says_which_to_install(argv, extra):
    out = python(f"from rhodec_mav.cli.main import main\nsys.exit(main({argv!r}))")
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
    assert f"needs the '{extra}' extra" in out.stderr
    assert f"pip install 'rhodec-mav[{extra}]'" in out.stderr
