"""Result files of the experiments: CSV, JSON and PNG plots (matplotlib, Agg backend)."""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numpy as np

from rhodec_mav.experiments.fig2 import FIG2_LABELS, FIG2_POLICIES, Fig2Result
from rhodec_mav.experiments.sectors import (
    METRICS,
    MIN_SEEDS_FOR_CI,
    POLICY_LABELS,
    SectorsResult,
    entropy_band,
)
from rhodec_mav.experiments.table2 import (
    PAPER_TABLE_II,
    EpisodeResult,
    Table2Result,
    markdown_table2,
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


#: Two lines closer than this everywhere (value units) are drawn and labelled as overlapping.
OVERLAP_TOLERANCE = 0.01


def overlapping_lines(result: Fig2Result, tol: float = OVERLAP_TOLERANCE) -> dict[str, str]:
    """policy → the first earlier policy whose line it overlaps (max |ΔV| over p ≤ ``tol``)."""
    out: dict[str, str] = {}
    for k, name in enumerate(FIG2_POLICIES):
        for other in FIG2_POLICIES[:k]:
            if other in out:
                continue
            if float(np.max(np.abs(result.values[name] - result.values[other]))) <= tol:
                out[name] = other
                break
    return out


def plot_fig2(result: Fig2Result, path: Path) -> Path:
    """The paper's Fig. 2: V(π) of each policy against P(target neutral), h = result.horizon.

    Lines that overlap another one within ``OVERLAP_TOLERANCE`` everywhere are drawn with
    their own dashes and hollow markers on top of it and labelled "overlaps …" in the legend.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(11.0, 5.2))
    styles = {
        "optimal": {"color": "black", "lw": 2.5, "marker": "o", "ms": 4},
        "cameras_only": {"color": "tab:blue", "marker": "s", "ms": 4},
        "fixed_roles_cr": {"color": "tab:red", "ls": "-", "lw": 3.0, "alpha": 0.6},
        "fixed_roles_rc": {"color": "tab:cyan", "ls": (0, (4, 3)), "lw": 1.6, "marker": "^",
                           "ms": 6, "mfc": "none", "markevery": 2},
        "turn_taking_cr": {"color": "tab:green", "ls": "-", "lw": 3.0, "alpha": 0.6},
        "turn_taking_rc": {"color": "tab:purple", "ls": (0, (1, 2)), "lw": 1.8, "marker": "v",
                           "ms": 6, "mfc": "none", "markevery": (1, 2)},
        "random": {"color": "tab:gray", "ls": "--", "marker": "x", "ms": 4},
    }
    overlaps = overlapping_lines(result)
    short = {"fixed_roles_cr": "2", "fixed_roles_rc": "3", "turn_taking_cr": "4",
             "turn_taking_rc": "5", "cameras_only": "1", "optimal": "optimal", "random": "random"}
    for k in FIG2_POLICIES:
        label = FIG2_LABELS[k]
        if k in overlaps:
            gap = float(np.max(np.abs(result.values[k] - result.values[overlaps[k]])))
            how = "identical" if gap < 1e-9 else f"max |ΔV| = {gap:.3f}"
            label += f"\n   (overlaps {short[overlaps[k]]}: {how})"
        ax.plot(result.p_values, result.values[k], label=label, **styles[k])
    ax.set_xlabel("initial probability that the target is neutral, P(neutral) (location uniform)")
    ax.set_ylabel(f"value V(π) = E[Σ_{{t<{result.horizon}}} ρ(b_t, a_t)]\n"
                  f"= expected reward − entropy of b_t [bits], h = {result.horizon}")
    obj = "" if result.objective == "paper" else f", objective '{result.objective}'"
    ax.set_title(f"Fig. 2 of Lauri et al. (ICRA 2017): optimal and heuristic policies, "
                 f"h = {result.horizon}{obj}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
    radar_users = [k for k in FIG2_POLICIES if k.startswith(("fixed_roles", "turn_taking"))]
    if radar_users:
        V = np.vstack([result.values[k] for k in radar_users])
        spread = float(np.max(V.max(axis=0) - V.min(axis=0)))
        ax.text(1.02, 0.02, f"lines 2–5 lie within {spread:.3f} of each other\n"
                f"at every P(neutral) (they overlap at this scale)",
                transform=ax.transAxes, fontsize=8, va="bottom")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


# ---- Table II ---------------------------------------------------------------------------
def write_table2_episodes_csv(result: Table2Result, path: Path) -> Path:
    """Every (row, episode): seed, total, status, reward parts, radar uses, solve time, and the
    run's world status (``status`` is the episode's drawn target status)."""
    names = [f.name for f in fields(EpisodeResult)]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[*names, "world_status"])
        w.writeheader()
        for eps in result.episodes_by_row.values():
            for e in eps:
                w.writerow({**asdict(e), "world_status": result.world_status})
    return path


def write_table2_summary_csv(result: Table2Result, path: Path) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["row", "label", "n", "mean", "std", "ci95", "paper_mean", "paper_ci95",
                    "world_status", "reading"])
        for row in result.rows():
            s = result.summary(row)
            paper = PAPER_TABLE_II.get(row)
            w.writerow([
                row, row_label(row), s.n, f"{s.mean:.6f}", f"{s.std:.6f}", f"{s.ci95:.6f}",
                "" if paper is None else paper[0], "" if paper is None else paper[1],
                result.world_status, result.reading.label(),
            ])
    return path


def write_table2_markdown(result: Table2Result, path: Path) -> Path:
    """``table2.md``: the Markdown table of docs/reproduction.md (``markdown_table2``)."""
    path.write_text(markdown_table2(result) + "\n")
    return path


def write_table2_json(result: Table2Result, path: Path) -> Path:
    path.write_text(json.dumps(result.to_json(), indent=1))
    return path


def plot_table2(result: Table2Result, path: Path) -> Path:
    """The paper's Table II as a figure, in two panels sharing the rows.

    Top: each row's mean over all episodes with its 95 % CI (t-interval) and, beside it, the
    paper's mean ± CI. Bottom: the same rows split by the world's target status (mean ± 95 %
    CI per status, n in the legend), with the paper's means for reference.
    """
    plt = _pyplot()
    rows = list(result.rows())
    x = np.arange(len(rows))
    statuses = sorted({s for r in rows for s in result.statuses(r)})
    palette = {"hostile": "tab:red", "neutral": "tab:green"}
    extra = iter(["tab:blue", "tab:orange", "tab:purple", "tab:brown"])
    colors = {st: palette.get(st) or next(extra, "tab:gray") for st in statuses}
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(11.0, 8.6), sharex=True)
    paper_x = [k for k, r in enumerate(rows) if r in PAPER_TABLE_II]
    paper_m = [PAPER_TABLE_II[rows[k]][0] for k in paper_x]
    paper_c = [PAPER_TABLE_II[rows[k]][1] for k in paper_x]

    for axis in (ax, ax2):  # the rows the paper reports (both orders pooled) stand out
        for k in paper_x:
            axis.axvspan(k - 0.45, k + 0.45, color="tab:blue", alpha=0.05, lw=0)
    sums = [result.summary(r) for r in rows]
    ax.errorbar(x - 0.14, [s.mean for s in sums], yerr=[s.ci95 for s in sums], fmt="o",
                color="black", capsize=4, ms=6, label="ours: mean ± 95% CI")
    ax.errorbar(np.array(paper_x) + 0.14, paper_m, yerr=paper_c, fmt="*", color="tab:blue",
                capsize=4, ms=10, label="paper's Table II: mean ± 95% CI")
    for k, s in enumerate(sums):
        ax.annotate(f"{s.mean:.1f}", (k - 0.14, s.mean), textcoords="offset points",
                    xytext=(-4, 0), ha="right", va="center", fontsize=7, rotation=90)
    for k, m in zip(paper_x, paper_m, strict=True):
        ax.annotate(f"{m:.1f}", (k + 0.14, m), textcoords="offset points", xytext=(4, 0),
                    ha="left", va="center", fontsize=7, color="tab:blue", rotation=90)
    ax.set_ylabel(f"episode total Σ ρ(b_t, a_t)\n({result.steps} steps, '{result.objective}')")
    ax.set_title(f"Table II of Lauri et al. (ICRA 2017) — {result.reading.label()} "
                 f"(the planner's b0: the mission's); {result.episodes} episodes × "
                 f"{result.steps} steps, seed {result.seed}", fontsize=10)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="best")

    width = 0.5 / max(1, len(statuses))
    for j, st in enumerate(statuses):
        xs, ms, cs, n_st = [], [], [], 0
        for k, row in enumerate(rows):
            sub = result.summary_by_status(row).get(st)
            if sub is not None and sub.n:
                xs.append(k - 0.25 + width * (j + 0.5))
                ms.append(sub.mean)
                cs.append(sub.ci95)
                if k == 0:
                    n_st = sub.n
        ax2.errorbar(xs, ms, yerr=cs, fmt="o", color=colors[st], capsize=3, ms=5,
                     label=f"ours, target {st} ({n_st} of {result.episodes} episodes)")
    ax2.plot(np.array(paper_x) + 0.3, paper_m, "*", color="tab:blue", ms=9, alpha=0.7,
             label="paper's mean")
    ax2.set_ylabel("episode total by the world's\ntarget status (mean ± 95% CI)")
    ax2.set_title("split by target status", fontsize=10)
    ax2.grid(True, axis="y", alpha=0.3)
    ax2.legend(fontsize=8, loc="best")
    ax2.set_xticks(x)
    ax2.set_xticklabels([row_label(r) for r in rows], rotation=30, ha="right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# ---- sector tracking --------------------------------------------------------------------
def write_sectors_outputs(result: SectorsResult, out: Any) -> list[Any]:
    """``episodes.csv`` (one row per policy and seed), ``entropy.csv`` (H_t per policy, seed),
    ``summary.json`` and ``entropy.png`` in directory ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ep_path = out / "episodes.csv"
    with ep_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["policy", "seed", *METRICS])
        for p in result.policies:
            for e in result.episodes[p]:
                w.writerow([p, e.seed, *(f"{float(getattr(e, m)):.10g}" for m in METRICS)])
    h_path = out / "entropy.csv"
    with h_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        n = result.params.steps
        w.writerow(["policy", "seed", *(f"t{t}" for t in range(n + 1))])
        for p in result.policies:
            for e in result.episodes[p]:
                w.writerow([p, e.seed, *(f"{x:.6g}" for x in e.entropy)])
    j_path = out / "summary.json"
    j_path.write_text(json.dumps(result.to_json(), indent=2, default=float) + "\n")
    png = plot_sector_entropy(result, out / "entropy.png")
    return [ep_path, h_path, j_path, png]


def plot_sector_entropy(result: Any, path: Path) -> Path:
    """Entropy of the KF position estimate over time, for a ``sectors.SectorsResult``.

    Top left: the mean over seeds of every policy, overlaid (no bands). Top right: the episode
    of seed ``seeds[0]``. Bottom: one small panel per policy (shared axes) with its mean and,
    with n ≥ ``sectors.MIN_SEEDS_FOR_CI`` seeds, the 95 % CI of the mean
    (``sectors.entropy_band``) as a band — one band per panel, so bands never overlap; with
    fewer seeds no CI is drawn. One legend, below the plots.
    """

    plt = _pyplot()
    colors = {"rho": "black", "rho_paper": "tab:purple", "sweep": "tab:red",
              "random": "tab:gray", "all_data": "tab:green"}
    styles = {"rho": "-", "rho_paper": "--", "sweep": "-", "random": ":", "all_data": "-."}
    n = len(result.seeds)
    k = max(1, len(result.policies))
    fig = plt.figure(figsize=(13.0, 8.2))
    grid = fig.add_gridspec(2, k * 2, height_ratios=[1.25, 1.0])
    ax = fig.add_subplot(grid[0, : (k * 2 * 2) // 3])
    ax2 = fig.add_subplot(grid[0, (k * 2 * 2) // 3:], sharey=ax)
    small = [fig.add_subplot(grid[1, 2 * j: 2 * j + 2], sharey=ax) for j in range(k)]
    for j, p in enumerate(result.policies):
        H = result.entropy_curves(p)
        t = np.arange(H.shape[1])
        m = H.mean(axis=0)
        col, ls = colors.get(p), styles.get(p, "-")
        ax.plot(t, m, color=col, lw=1.6, ls=ls, label=POLICY_LABELS.get(p, p))
        ax2.plot(result.episodes[p][0].entropy, color=col, lw=1.0, ls=ls)
        half = entropy_band(H)
        axp = small[j]
        axp.plot(t, m, color=col, lw=1.2, ls=ls)
        if half is not None:
            axp.fill_between(t, m - half, m + half, color=col, alpha=0.25, lw=0)
        axp.set_title(f"{POLICY_LABELS.get(p, p)}\nmean over t: {H[:, 1:].mean():.2f} nats",
                      fontsize=8)
        axp.set_xlabel("t [s]", fontsize=8)
        axp.grid(True, alpha=0.3)
        axp.tick_params(labelsize=7)
        if j:
            axp.tick_params(labelleft=False)
    small[0].set_ylabel("mean ± 95% CI [nats]" if n >= MIN_SEEDS_FOR_CI else "mean [nats]",
                        fontsize=8)
    ax.set_xlabel("time step t [s]")
    ax.set_ylabel("differential entropy of the\nposition estimate [nats]")
    what = ("mean over seeds; below: each policy with its 95% CI band"
            if n >= MIN_SEEDS_FOR_CI
            else f"mean over seeds (no CI drawn for fewer than {MIN_SEEDS_FOR_CI} seeds)")
    ax.set_title(f"Sector tracking (paper Sec. VI, simulated), {n} seeds: {what}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax2.set_title(f"one episode: seed {result.seeds[0]}", fontsize=10)
    ax2.set_xlabel("time step t [s]")
    ax2.tick_params(labelleft=False)
    ax2.grid(True, alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(5, len(labels)), fontsize=9,
               frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=110)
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
        write_table2_markdown(result, out / "table2.md"),
        plot_table2(result, out / "table2.png"),
    ]
