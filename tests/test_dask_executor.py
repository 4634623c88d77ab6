"""``--executor dask`` (issue #18, "Sweeps beyond one machine"): the experiment sweeps give the
same outputs, bit for bit (timings aside), on the local process pool and on Dask workers.

One 2-worker ``distributed.LocalCluster`` on 127.0.0.1 (no dashboard) serves the module's
comparisons through its address, as a scheduler on another machine would; one command starts
and closes its own local cluster. Every cluster is closed at the end of its test or module.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from rhodec_mav.errors import ExecutorUnavailable
from rhodec_mav.experiments.common import ExperimentSource, resolve_mission_path
from rhodec_mav.experiments.fig2 import run_fig2
from rhodec_mav.experiments.parallel import Executor, parallel_map
from rhodec_mav.experiments.report import (
    write_fig2_csv,
    write_table2_episodes_csv,
    write_table2_json,
    write_table2_markdown,
    write_table2_summary_csv,
)
from rhodec_mav.experiments.table2 import run_table2

#: one pytest-xdist unit, so that its module's LocalCluster is built once
pytestmark = pytest.mark.xdist_group("test_dask_executor")

distributed = pytest.importorskip("distributed")

SOURCE = ExperimentSource(str(resolve_mission_path(None)))
#: Fields that are wall-clock measurements, not results.
TIMINGS = ("wall_seconds", "total_solve_seconds", "solve_seconds")


@pytest.fixture(scope="module")
def scheduler():
    """The address of a 2-worker local cluster on loopback, closed after the module."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None,
                                  scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as c:
        assert c.scheduler_address.startswith("tcp://127.0.0.1:")
        yield c.scheduler_address


def _table2_files(result, tmp_path):
    """The table2 outputs as text, timing fields removed (JSON keys, the CSV column)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    data = json.loads(write_table2_json(result, tmp_path / "t.json").read_text())
    for key in TIMINGS[:2]:
        assert data.pop(key) >= 0
    for eps in data["episodes_by_row"].values():
        for e in eps:
            assert e.pop("solve_seconds") >= 0
    rows = list(csv.DictReader(write_table2_episodes_csv(result, tmp_path / "e.csv").open()))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=[k for k in rows[0] if k != "solve_seconds"],
                       extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    return {
        "json": json.dumps(data, sort_keys=True),
        "episodes.csv": buf.getvalue(),
        "summary.csv": write_table2_summary_csv(result, tmp_path / "s.csv").read_text(),
        "table2.md": write_table2_markdown(result, tmp_path / "t.md").read_text(),
    }


@pytest.mark.slow
def test_fig2_and_table2_equal_on_the_process_pool_and_on_dask(scheduler, tmp_path):
    dask = Executor("dask", scheduler)
    ps = [0.0, 0.3, 0.7, 1.0]
    # Two objectives in a row on the same workers: the per-worker model is rebuilt when the
    # sweep's source changes.
    for source in (ExperimentSource(SOURCE.mission_path, "final"), SOURCE):
        a = run_fig2(source, horizon=3, p_values=ps, workers=2)
        b = run_fig2(source, horizon=3, p_values=ps, executor=dask)
        fa = write_fig2_csv(a, tmp_path / "a.csv").read_bytes()
        fb = write_fig2_csv(b, tmp_path / "b.csv").read_bytes()
        assert fa == fb and fa.count(b"\n") == len(ps) + 1
    kw = dict(periods=(1, 3), episodes=3, steps=6, seed=5)
    a = run_table2(SOURCE, workers=2, **kw)
    b = run_table2(SOURCE, executor=dask, **kw)
    assert a.workers == b.workers == 2
    assert _table2_files(a, tmp_path / "a") == _table2_files(b, tmp_path / "b")
    assert b.total_solves == 3 * (6 + 2) and len(b.episodes_by_row["random"]) == 3


def test_sectors_equal_on_the_process_pool_and_on_dask(scheduler):
    pytest.importorskip("filterpy")
    import numpy as np

    from rhodec_mav.domains.sector_tracking import SectorTrackingParams
    from rhodec_mav.experiments.sectors import run_sectors

    # The planning row (rho) costs ~4 s of model building per seed; its determinism across
    # processes is checked by test_experiments_readings, the planners' here by fig2/table2.
    kw = dict(seeds=range(3), steps=5, policies=("sweep", "random", "all_data"))
    a = run_sectors(SectorTrackingParams(), workers=1, **kw)
    b = run_sectors(SectorTrackingParams(), executor=Executor("dask", scheduler), **kw)
    ja, jb = a.to_json(), b.to_json()
    for key in ("wall_seconds", "solve_seconds"):
        ja.pop(key), jb.pop(key)
    assert json.dumps(ja, sort_keys=True) == json.dumps(jb, sort_keys=True)
    for p in kw["policies"]:
        for x, y in zip(a.episodes[p], b.episodes[p], strict=True):
            np.testing.assert_array_equal(x.entropy, y.entropy)
            np.testing.assert_array_equal(x.actions, y.actions)


def _fail_on_three(x: int) -> int:
    if x == 3:
        raise ValueError("task three fails")
    return x * x


def test_results_in_task_order_and_a_task_error_is_raised_here(scheduler):
    dask = Executor("dask", scheduler)
    stats: dict = {}
    assert parallel_map(_fail_on_three, [5, 4, 2, 1, 0], executor=dask, stats=stats) == [
        25, 16, 4, 1, 0]
    assert stats == {"workers": 2}
    with pytest.raises(ValueError, match="task three fails"):
        parallel_map(_fail_on_three, [1, 2, 3, 4], executor=dask)


def test_no_scheduler_at_the_address_is_a_user_error(monkeypatch):
    from rhodec_mav.errors import user_errors
    from rhodec_mav.experiments import dask_executor

    monkeypatch.setattr(dask_executor, "CONNECT_TIMEOUT_S", 1.0)
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ExecutorUnavailable, match=f"no Dask scheduler answered at tcp://127.0.0.1:{port}"):
        parallel_map(_fail_on_three, [1, 2], executor=Executor("dask", f"tcp://127.0.0.1:{port}"))
    assert ExecutorUnavailable in user_errors()


def _parse(argv):
    from rhodec_mav.cli.experiment import register
    from rhodec_mav.errors import one_line_error

    parser = argparse.ArgumentParser(prog="rhodec-gcs")
    register(parser.add_subparsers(dest="command", required=True))
    one_line_error(parser)
    return parser.parse_args(argv)


def test_cli_options(capsys):
    from rhodec_mav.cli.executor_options import executor_from_args

    for sub in ("fig2", "table2", "sectors"):
        args = _parse(["experiment", sub])
        assert executor_from_args(args) == Executor("local")
        args = _parse(["experiment", sub, "--executor", "dask"])
        assert executor_from_args(args) == Executor("dask")
        args = _parse(["experiment", sub, "--dask-address", "tcp://10.0.0.5:8786"])
        assert executor_from_args(args) == Executor("dask", "tcp://10.0.0.5:8786")
    for argv, message in [
        (["--executor", "local", "--dask-address", "tcp://h:1"], "needs --executor dask"),
        (["--dask-address", "tcp://h:1", "--workers", "2"], "has its own workers"),
    ]:
        with pytest.raises(SystemExit) as exc:
            executor_from_args(_parse(["experiment", "fig2", *argv]))
        assert exc.value.code == 2 and message in capsys.readouterr().err
    for bad in ("h:1", "tcp://h", "tcp://h:0", "http://h:1", "tcp://h:99999"):
        with pytest.raises(SystemExit) as exc:
            _parse(["experiment", "table2", "--dask-address", bad])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "expected a scheduler address" in err


def test_cli_fig2_on_its_own_local_cluster(tmp_path, capsys):
    """``--executor dask`` without an address: the command starts a 2-worker loopback cluster,
    closes it when done, and writes the process pool's output (quietly: no Dask log)."""
    args = _parse(["experiment", "fig2", "--step", "0.5", "--quiet", "--executor", "dask",
                   "--out", str(tmp_path / "dask")])
    assert args.func(args) == 0
    assert capsys.readouterr() == ("", "")
    local = run_fig2(SOURCE, horizon=3, p_values=[0.0, 0.5, 1.0], workers=1)
    assert (tmp_path / "dask" / "fig2.csv").read_bytes() == write_fig2_csv(
        local, tmp_path / "local.csv").read_bytes()


def test_missing_dask_extra_is_one_line_naming_it():
    code = (
        "import sys\n"
        "class Blocker:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in {'dask', 'distributed'}:\n"
        "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
        "sys.meta_path.insert(0, Blocker())\n"
        "from rhodec_mav.cli.main import main\n"
        "sys.exit(main(['experiment', 'table2', '--executor', 'dask', '--episodes', '1']))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
    assert "--executor dask needs the 'dask' extra" in out.stderr
    assert "pip install 'rhodec-mav[dask]'" in out.stderr


def test_a_packaged_mission_is_found_in_a_worker_installed_elsewhere(tmp_path):
    from rhodec_mav.missions import DEFAULT_MISSION

    other = "/opt/other-venv/lib/python3.11/site-packages/rhodec_mav/missions/"
    src = ExperimentSource(other + "two_mav_tracking.toml")
    assert src.mission_file() == DEFAULT_MISSION
    assert src.load()[1].n_states == SOURCE.load()[1].n_states
    mine = tmp_path / "rhodec_mav" / "missions" / "two_mav_tracking.toml"  # a file that exists
    mine.parent.mkdir(parents=True)
    mine.write_text(DEFAULT_MISSION.read_text())
    assert ExperimentSource(str(mine)).mission_file() == mine
    assert ExperimentSource(other + "no_such.toml").mission_file() == Path(other + "no_such.toml")
    assert ExperimentSource("/elsewhere/m.toml").mission_file() == Path("/elsewhere/m.toml")


def test_a_scheduler_without_workers_is_a_user_error(monkeypatch):
    from rhodec_mav.experiments import dask_executor

    monkeypatch.setattr(dask_executor, "CONNECT_TIMEOUT_S", 1.0)
    with distributed.LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address=None,
                                  scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as c:
        with pytest.raises(ExecutorUnavailable, match="has no worker after 1 s"):
            parallel_map(_fail_on_three, [1, 2], executor=Executor("dask", c.scheduler_address))
