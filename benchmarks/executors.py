"""The experiment sweeps on the local process pool and on Dask (issue #18, point 5).

    .venv/bin/python benchmarks/executors.py [--workers 2] [--episodes 10] [--repeat 3]
                                             [--dask-address tcp://HOST:PORT]

Runs Fig. 2 (21 points, h = 3) and Table II (``--episodes`` × 51 steps, c = 1, 2, 3) on

* ``local``: the process pool of ``--workers`` processes (``--executor local``);
* ``dask``:  a ``distributed.LocalCluster`` of ``--workers`` processes on 127.0.0.1, started
  and closed inside the timed call (``--executor dask``);
* ``dask@ADDRESS``: the workers of a running scheduler, when ``--dask-address`` is given;

and prints one row per (sweep, executor): wall seconds of the call (cluster start included;
the minimum over ``--repeat`` rounds, the executors interleaved within each round), its
ratio to ``local`` measured in the same run, and whether every output (fig2.csv; the
Table II JSON, episodes CSV, summary CSV and Markdown with the timing fields removed) is
identical to ``local``'s, byte for byte.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import tempfile
import time
from pathlib import Path

from rhodec_mav.experiments.common import ExperimentSource, resolve_mission_path
from rhodec_mav.experiments.fig2 import run_fig2
from rhodec_mav.experiments.parallel import Executor
from rhodec_mav.experiments.report import (
    write_fig2_csv,
    write_table2_episodes_csv,
    write_table2_json,
    write_table2_markdown,
    write_table2_summary_csv,
)
from rhodec_mav.experiments.table2 import run_table2


def fig2_outputs(result, tmp: Path) -> dict[str, bytes]:
    return {"fig2.csv": write_fig2_csv(result, tmp / "fig2.csv").read_bytes()}


def table2_outputs(result, tmp: Path) -> dict[str, bytes]:
    """The Table II files without the wall-clock fields (wall_seconds, solve_seconds)."""
    data = json.loads(write_table2_json(result, tmp / "t.json").read_text())
    data.pop("wall_seconds"), data.pop("total_solve_seconds")
    for eps in data["episodes_by_row"].values():
        for e in eps:
            e.pop("solve_seconds")
    rows = list(csv.DictReader(write_table2_episodes_csv(result, tmp / "e.csv").open()))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=[k for k in rows[0] if k != "solve_seconds"],
                       extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    return {
        "table2.json": json.dumps(data, sort_keys=True).encode(),
        "table2_episodes.csv": buf.getvalue().encode(),
        "table2_summary.csv": write_table2_summary_csv(result, tmp / "s.csv").read_bytes(),
        "table2.md": write_table2_markdown(result, tmp / "t.md").read_bytes(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--dask-address", default=None)
    args = ap.parse_args()
    source = ExperimentSource(str(resolve_mission_path(None)))
    executors: list[tuple[str, Executor, int | None]] = [
        ("local", Executor("local"), args.workers),
        ("dask", Executor("dask"), args.workers),
    ]
    if args.dask_address:
        executors.append((f"dask@{args.dask_address}", Executor("dask", args.dask_address),
                          None))
    sweeps = {
        "fig2 (21 p, h=3)": (
            lambda ex, w: run_fig2(source, horizon=3, workers=w, executor=ex), fig2_outputs),
        f"table2 ({args.episodes} ep x 51 steps)": (
            lambda ex, w: run_table2(source, episodes=args.episodes, steps=51, seed=0,
                                     workers=w, executor=ex), table2_outputs),
    }
    print(f"{'sweep':<28} {'executor':<28} {'wall s':>8} {'/ local':>8}  identical to local")
    with tempfile.TemporaryDirectory() as tmpdir:
        for sweep, (run, outputs) in sweeps.items():
            walls: dict[str, float] = {}
            files: dict[str, dict[str, bytes]] = {}
            for rnd in range(args.repeat):
                for name, ex, workers in executors:
                    t0 = time.perf_counter()
                    result = run(ex, workers)
                    wall = time.perf_counter() - t0
                    walls[name] = min(wall, walls.get(name, wall))
                    tmp = Path(tmpdir) / f"{len(sweep)}-{rnd}-{name.replace('/', '_')}"
                    tmp.mkdir()
                    got = outputs(result, tmp)
                    assert files.setdefault(name, got) == got, f"{name}: not reproducible"
            ref, base = files["local"], walls["local"]
            for name, _, _ in executors:
                diff = [k for k in ref if ref[k] != files[name].get(k)]
                same = ("(reference)" if name == "local" else
                        "yes, " + ", ".join(ref) if not diff else "NO: " + ", ".join(diff))
                print(f"{sweep:<28} {name:<28} {walls[name]:>8.2f} "
                      f"{walls[name] / base:>8.2f}  {same}", flush=True)


if __name__ == "__main__":
    main()
