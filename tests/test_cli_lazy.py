"""rhodec-gcs imports only the chosen subcommand's module (start-up time, issue #18)."""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys

import pytest

from rhodec_mav.cli.main import COMMAND_MODULES, COMMANDS

HEAVY = ("zenoh", "pymavlink", "scipy", "matplotlib", "filterpy", "mavsdk", "dask", "distributed")


def test_help_lines_equal_the_modules_own() -> None:
    assert {m for m, _ in COMMANDS.values()} == set(COMMAND_MODULES)
    for module_name in COMMAND_MODULES:
        parser = argparse.ArgumentParser()
        sub = parser.add_subparsers()
        importlib.import_module(module_name).register(sub)
        helps = {a.dest: a.help for a in sub._choices_actions}
        for command, (owner, help_line) in COMMANDS.items():
            if owner == module_name:
                assert helps.get(command) == help_line, command
        assert {c for c, (m, _) in COMMANDS.items() if m == module_name} == set(helps)


def _modules_after(argv: list[str]) -> tuple[set[str], str]:
    code = (
        "import sys, json, io, contextlib\n"
        "from rhodec_mav.cli.main import main\n"
        "out = io.StringIO()\n"
        "with contextlib.redirect_stdout(out):\n"
        "    try:\n"
        f"        main({argv!r})\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print(json.dumps(sorted(sys.modules)))\n"
        "print(json.dumps(out.getvalue()))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    mods, out = proc.stdout.splitlines()[-2:]
    return set(json.loads(mods)), json.loads(out)


@pytest.mark.parametrize(
    "argv", [["--help"], ["solve", "--help"], ["solve", "dectiger", "--horizon", "2", "--json"]]
)
def test_solve_imports_no_runtime_and_no_heavy_extra(argv: list[str]) -> None:
    mods, out = _modules_after(argv)
    loaded = sorted(m for m in mods if m.split(".")[0] in HEAVY)
    assert loaded == []
    assert not any(m.startswith(("rhodec_mav.runtime", "rhodec_mav.experiments")) for m in mods)
    assert "rhodec_mav.cli.run" not in mods and "rhodec_mav.cli.demo" not in mods
    if argv[0] == "--help":
        for command in COMMANDS:  # every subcommand is still listed
            assert command in out
        assert "rhodec_mav.cli.plan" not in mods
    if "--json" in argv:
        assert json.loads(out)["value"] == pytest.approx(-4.0)
