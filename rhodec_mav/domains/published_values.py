"""The published optimal values of the benchmarks (``benchmark_values.tsv``, package data,
with its sources): :func:`benchmark_values`, also importable from
:mod:`rhodec_mav.domains.benchmarks`."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BenchmarkValue:
    """A published optimal value V*(b0) of ``problem`` at ``horizon`` with ``discount``."""

    problem: str
    discount: float
    horizon: int
    value: float


def benchmark_values() -> tuple[BenchmarkValue, ...]:
    """Rows of ``benchmark_values.tsv`` (package data): problem, discount, horizon, value."""
    import csv
    from importlib import resources

    text = resources.files("rhodec_mav.domains").joinpath("benchmark_values.tsv").read_text(
        encoding="utf-8"
    )
    lines = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    return tuple(
        BenchmarkValue(r["problem"], float(r["discount"]), int(r["horizon"]), float(r["value"]))
        for r in csv.DictReader(lines, delimiter="\t")
    )
