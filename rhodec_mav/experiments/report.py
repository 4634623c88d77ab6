"""Result files of the experiments: CSV, JSON and PNG plots (matplotlib, Agg backend)."""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np

from rhodec_mav.experiments.fig2 import FIG2_LABELS, FIG2_POLICIES, Fig2Result
from rhodec_mav.experiments.table2 import (
    PAPER_TABLE_II,
    EpisodeResult,
    Table2Result,
    row_label,
)


def _pyplot():  # noqa: ANN202 - matplotlib.pyplot module
    from rhodec_mav.extras import require_extra

    require_extra("experiments", "matplotlib", "plotting").use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ---- Fig. 2 -----------------------------------------------------------------------------
def write_fig2_csv(result: Fig2Result, path: Path) -> Path:
    """One row per p: p_neutral, the value of each policy, the solver's upper bound."""
    rows = result.rows()
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: f"{v:.10g}" for k, v in r.items()})
    return path


def plot_fig2(result: Fig2Result, path: Path) -> Path:
    """One line per policy, value against P(target neutral)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10.5, 5.0))
    styles = {
        "optimal": {"color": "black", "lw": 2.5, "marker": "o", "ms": 4},
        "cameras_only": {"color": "tab:blue", "marker": "s", "ms": 3},
        "fixed_roles_cr": {"color": "tab:red", "ls": "-"},
        "fixed_roles_rc": {"color": "tab:cyan", "ls": "--"},
        "turn_taking_cr": {"color": "tab:green", "ls": "-."},
        "turn_taking_rc": {"color": "tab:purple", "ls": ":"},
        "random": {"color": "tab:gray", "ls": "--", "marker": "x", "ms": 4},
    }
    for k in FIG2_POLICIES:
        ax.plot(result.p_values, result.values[k], label=FIG2_LABELS[k], **styles[k])
    ax.set_xlabel("initial probability that the target is neutral (location uniform)")
    ax.set_ylabel(f"value V(π), h = {result.horizon}, objective '{result.objective}'")
    ax.set_title(f"Fig. 2 reproduction — {result.mission}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


# ---- Table II ---------------------------------------------------------------------------
def write_table2_episodes_csv(result: Table2Result, path: Path) -> Path:
    """Every (row, episode): seed, total, status, reward parts, radar uses, solve time."""
    names = [f.name for f in fields(EpisodeResult)]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=names)
        w.writeheader()
        for eps in result.episodes_by_row.values():
            for e in eps:
                w.writerow(asdict(e))
    return path


def write_table2_summary_csv(result: Table2Result, path: Path) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["row", "label", "n", "mean", "std", "ci95", "paper_mean", "paper_ci95"])
        for row in result.rows():
            s = result.summary(row)
            paper = PAPER_TABLE_II.get(row)
            w.writerow([
                row, row_label(row), s.n, f"{s.mean:.6f}", f"{s.std:.6f}", f"{s.ci95:.6f}",
                "" if paper is None else paper[0], "" if paper is None else paper[1],
            ])
    return path


def write_table2_json(result: Table2Result, path: Path) -> Path:
    path.write_text(json.dumps(result.to_json(), indent=1))
    return path


def plot_table2(result: Table2Result, path: Path) -> Path:
    """Box plot of episode totals per row, one box per target status, paper means marked."""
    plt = _pyplot()
    rows = list(result.rows())
    statuses = sorted({s for r in rows for s in result.statuses(r)})
    palette = {"hostile": "tab:red", "neutral": "tab:green"}
    extra = iter(["tab:blue", "tab:orange", "tab:purple", "tab:brown"])
    colors = [palette.get(st) or next(extra, "tab:gray") for st in statuses]
    first = rows[0]
    fig, ax = plt.subplots(figsize=(11.0, 5.5))
    width = 0.8 / max(1, len(statuses))
    for j, st in enumerate(statuses):
        data, pos = [], []
        for k, row in enumerate(rows):
            x = result.returns(row)[np.array(result.statuses(row)) == st]
            if x.size:
                data.append(x)
                pos.append(k - 0.4 + width * (j + 0.5))
        bp = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True,
                        manage_ticks=False, flierprops={"ms": 3})
        for patch in bp["boxes"]:
            patch.set_facecolor(colors[j])
            patch.set_alpha(0.45)
        n_st = result.statuses(first).count(st)
        ax.plot([], [], color=colors[j], lw=8, alpha=0.45,
                label=f"target {st} ({n_st} of {result.episodes} episodes)")
    means = [result.summary(r).mean for r in rows]
    ax.plot(range(len(rows)), means, "kD", ms=5, label="ours: mean of all episodes")
    paper_x = [k for k, r in enumerate(rows) if r in PAPER_TABLE_II]
    ax.plot(paper_x, [PAPER_TABLE_II[rows[k]][0] for k in paper_x], "b*", ms=10,
            label="paper's Table II mean")
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([row_label(r) for r in rows], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(f"episode total reward ({result.steps} steps, objective '{result.objective}')")
    ax.set_title(f"Table II reproduction — {result.episodes} episodes, seed {result.seed}")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def write_fig2_outputs(result: Fig2Result, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    return [write_fig2_csv(result, out / "fig2.csv"), plot_fig2(result, out / "fig2.png")]


def write_table2_outputs(result: Table2Result, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    return [
        write_table2_summary_csv(result, out / "table2_summary.csv"),
        write_table2_episodes_csv(result, out / "table2_episodes.csv"),
        write_table2_json(result, out / "table2.json"),
        plot_table2(result, out / "table2.png"),
    ]
