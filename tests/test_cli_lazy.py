"""rhodec-gcs imports only the chosen subcommand's module (start-up time, issue #18)."""

from __future__ import annotations

import argparse
import importlib
import json
import os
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


#: Environment variables that size the BLAS pool: removed for the child processes, so that
#: ``solve`` presets the pool as it does by default (planners/threads.py).
POOL_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def _child_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in POOL_VARIABLES}


def _modules_after(argv: list[str]) -> tuple[set[str], str]:
    """The modules loaded by ``main(argv)`` in a fresh process (taken before the child
    imports json to report them) and its stdout."""
    code = (
        "import sys, io, contextlib\n"
        "from rhodec_mav.cli.main import main\n"
        "out = io.StringIO()\n"
        "with contextlib.redirect_stdout(out):\n"
        "    try:\n"
        f"        main({argv!r})\n"
        "    except SystemExit:\n"
        "        pass\n"
        "mods = sorted(sys.modules)\n"
        "import json\n"
        "print(json.dumps(mods))\n"
        "print(json.dumps(out.getvalue()))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
        env=_child_env(),
    )
    mods, out = proc.stdout.splitlines()[-2:]
    return set(json.loads(mods)), json.loads(out)


#: Modules ``solve BENCHMARK`` (text output) must not load: each was loaded before the lazy
#: imports of issue #18 and is not needed to solve a benchmark and print the answer.
NOT_FOR_A_BENCHMARK = (
    "logging",  # rhodec_mav.logs: set up on logging's first import (none here)
    "traceback",  # (logging's)
    "threading",  # (logging's, threadpoolctl's)
    "json",  # model_hash, policy files, --json, JSON log records
    "hashlib",  # model_hash (--json, --policy-out)
    "tomllib",  # mission files
    "csv",  # the benchmark value table
    "importlib.resources",  # the benchmark value table
    "threadpoolctl",  # the BLAS pool is preset to MAA*'s one thread (planners/threads.py)
    "rhodec_mav.mission",  # only for a mission target (make_planner is in planners.registry)
    "rhodec_mav.domains.dpomdp",  # only for a .dpomdp target
    "rhodec_mav.planners.jesp",  # make_planner imports only the chosen planner
    "rhodec_mav.planners.auto",
    "rhodec_mav.planners.policy_graph",
    "rhodec_mav.planners.brute_force",
    "rhodec_mav.graph_mc",
    "shutil",  # argparse's help width (cli/main.help_width)
    "rhodec_mav.domains.published_values",  # the benchmark value table
    "rhodec_mav.evaluation",  # evaluate_batch's and simulate_episodes' result classes
)
#: ... and ``solve --help`` not these either (its choices come from light modules).
NOT_FOR_HELP = (
    "numpy", "rhodec_mav.model", "rhodec_mav.policy", "rhodec_mav.planners.bounds",
    "rhodec_mav.domains.benchmarks", "dataclasses",
)


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["solve", "--help"],
        ["solve", "dectiger", "--horizon", "2", "--json"],
        ["solve", "dectiger", "--horizon", "2"],
    ],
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
        assert "hashlib" not in mods and "_hashlib" not in mods  # a small model: rhodec_mav.digest
    if argv[0] == "solve" and "--help" in argv:
        assert "dectiger" in out and "policy_graph" in out and "hybrid" in out
        assert [m for m in NOT_FOR_A_BENCHMARK + NOT_FOR_HELP if m in mods] == []
    if argv[0] == "solve" and "--help" not in argv and "--json" not in argv:
        assert "value       -4.000000000" in out
        assert [m for m in NOT_FOR_A_BENCHMARK if m in mods] == []


def test_the_light_tables_equal_what_they_stand_for() -> None:
    """The names ``solve --help`` lists without importing the planners and the benchmarks."""
    from rhodec_mav import mission, missions
    from rhodec_mav.domains import benchmark_index
    from rhodec_mav.domains.benchmarks import BENCHMARKS, benchmark_names, is_benchmark
    from rhodec_mav.planners import JESP, AutoPlanner, BruteForce, MAAStar, PolicyGraphSearch
    from rhodec_mav.planners.bounds import BOUNDS
    from rhodec_mav.planners.registry import HEURISTICS, PLANNERS, make_planner

    assert HEURISTICS == tuple(BOUNDS)
    assert benchmark_index.NAMES == tuple(BENCHMARKS) == benchmark_names()
    assert all(is_benchmark(a) for a in benchmark_index.ALIASES) and not is_benchmark("nosuch")
    kinds = {"maa_star": MAAStar, "brute_force": BruteForce, "auto": AutoPlanner,
             "jesp": JESP, "policy_graph": PolicyGraphSearch}
    assert set(PLANNERS) == set(kinds)
    for name in PLANNERS:
        assert type(make_planner(name, "mpomdp")) is kinds[name]
    assert make_planner("maa_star", "qbg").heuristic == "qbg"
    assert mission.PLANNERS is PLANNERS and mission.make_planner is make_planner
    assert mission.resolve_mission is missions.resolve_mission


def _run_child(code: str, env: dict[str, str] | None = None) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=True, env=env or _child_env())
    return proc.stdout + proc.stderr


LOGGING_CHILD = """
import argparse, sys
from rhodec_mav.logs import setup_from_args
ns = argparse.Namespace(log_level={level!r}, log_format={fmt!r}, log_file=None)
deferred = setup_from_args(ns, defer={defer}) is None
print("deferred", deferred, "logging" in sys.modules, flush=True)
import warnings
warnings.warn_explicit("a warning", UserWarning, "f.py", 3)
import logging
logging.getLogger("x.y").info("an info record")
logging.getLogger("x.y").debug("a debug record")
warnings.showwarning("to a file", UserWarning, "g.py", 4, file=sys.stdout)
"""


@pytest.mark.parametrize(("level", "fmt"), [("info", "text"), ("warning", "json")])
def test_deferred_logging_prints_what_the_immediate_setup_prints(level: str, fmt: str) -> None:
    """rhodec-gcs sets logging up when it is first imported (rhodec_mav/logs.py): the
    warnings and records then come out as with the setup done at once."""
    import re

    def run(defer: bool) -> str:
        out = _run_child(LOGGING_CHILD.format(level=level, fmt=fmt, defer=defer))
        return re.sub(r"\d{4}-\d\d-\d\dT[0-9:.]+Z", "TIME", out)

    deferred, now = run(True), run(False)
    assert deferred.startswith("deferred True False") and now.startswith("deferred False True")
    assert deferred.split("\n", 1)[1] == now.split("\n", 1)[1]
    assert "a warning" in now and "g.py:4: UserWarning: to a file" in now
    assert ("an info record" in now) == (level == "info") and "a debug record" not in now


BLAS_CHILD = """
import os, sys
from rhodec_mav.planners import threads
{before}
preset = threads.preset_blas_threads(1)
import numpy as np
from threadpoolctl import threadpool_info
pools = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
with threads.blas_threads(1):
    np.ones((64, 64)) @ np.ones((64, 64))
print(preset, os.environ.get("OPENBLAS_NUM_THREADS"), pools, threads._CONTROLLER is None)
"""


def test_solve_presets_the_blas_pool_before_numpy_starts_it() -> None:
    """preset_blas_threads(1) before numpy: OpenBLAS starts with one thread and blas_threads(1)
    needs no threadpoolctl; numpy already imported or a pool variable set: nothing changes."""
    pytest.importorskip("threadpoolctl")
    import numpy as np

    blas = np.__config__.CONFIG["Build Dependencies"]["blas"]["name"]
    if "openblas" not in str(blas).lower():
        pytest.skip(f"numpy's BLAS is {blas}")
    assert _run_child(BLAS_CHILD.format(before="")).split() == ["True", "1", "[1]", "True"]
    from rhodec_mav.planners import threads

    before = dict(os.environ)
    assert not threads.preset_blas_threads(1) and dict(os.environ) == before  # numpy is loaded
    env = dict(_child_env(), OMP_NUM_THREADS="2")
    with_variable = _run_child(BLAS_CHILD.format(before=""), env).split()
    assert with_variable[:2] == ["False", "None"] and with_variable[-1] == "False"


@pytest.mark.parametrize("columns", [None, "60", "0", "-3", "wide"])
def test_help_width_is_argparses_default(monkeypatch, columns) -> None:
    """cli/main.help_width (argparse's default width without importing shutil)."""
    import shutil

    from rhodec_mav.cli.main import help_width

    if columns is None:
        monkeypatch.delenv("COLUMNS", raising=False)
    else:
        monkeypatch.setenv("COLUMNS", columns)
    assert help_width() == shutil.get_terminal_size().columns - 2


def test_model_hash_digest_is_hashlibs_whichever_implementation() -> None:
    import hashlib

    from rhodec_mav import digest
    from rhodec_mav.domains.benchmarks import benchmark_model
    from rhodec_mav.model import model_hash, tensor_bytes

    for size in (0, 1000, digest.SMALL_BYTES, digest.SMALL_BYTES + 1, 1 << 20):
        data = bytes(range(256)) * (size // 256) + b"x" * (size % 256)
        h = digest.sha256(size)
        h.update(data)
        assert h.hexdigest() == hashlib.sha256(data).hexdigest()
    model = benchmark_model("GridSmall")
    h = hashlib.sha256(json.dumps([list(model.n_actions), list(model.n_observations)]).encode())
    for key in ("T", "O", "R"):
        for chunk in tensor_bytes(model, key):
            h.update(chunk)
    assert model_hash(model) == h.hexdigest()


def test_gc_paused_restores_the_collector() -> None:
    """cli/startup.gc_paused: off inside, as before after (also after an exception)."""
    import gc

    from rhodec_mav.cli.startup import gc_paused

    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
        with gc_paused():
            assert not gc.isenabled()
        assert not gc.isenabled()  # the outer block enables it again, not the inner one
    assert gc.isenabled()
    with pytest.raises(KeyError), gc_paused():
        raise KeyError("x")
    assert gc.isenabled()
    gc.disable()
    try:
        with gc_paused():
            pass
        assert not gc.isenabled()  # it was disabled before: it stays so
    finally:
        gc.enable()
