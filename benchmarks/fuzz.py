"""Fuzz the packet decoders, the mission TOML loader and the ``.dpomdp`` parser at scale.

The same targets and strategies as ``tests/test_fuzz_inputs.py`` (``tests/fuzz_targets.py``),
with many more cases: by default 100 000 packet-decoder cases and 20 000 each for the mission
loader and the ``.dpomdp`` parser. A case that raises anything but the module's clear error,
or takes longer than ``CASE_SECONDS``, is a failure; the script prints the outcome counts per
target and exits 1 if any case failed::

    .venv/bin/python benchmarks/fuzz.py                    # 100 000 + 2 × 20 000 cases
    .venv/bin/python benchmarks/fuzz.py --decoder 2000 --other 500 --seed 3
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hypothesis import HealthCheck, given, seed, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from tests import fuzz_targets as F  # noqa: E402


def run_target(name: str, n: int, rng_seed: int, strategy: st.SearchStrategy,
               target: Callable[..., str]) -> dict[str, object]:
    """Run ``n`` cases of one target; returns counts, failures and seconds."""
    counts: Counter[str] = Counter()
    failures: list[str] = []

    @seed(rng_seed)
    @settings(max_examples=n, deadline=None, database=None,
              suppress_health_check=list(HealthCheck), phases=["generate"])
    @given(strategy)
    def case(args: tuple[object, ...]) -> None:
        try:
            counts[target(*args)] += 1
        except F.FuzzFailure as exc:
            counts["FAILURE"] += 1
            if len(failures) < 20:
                failures.append(str(exc)[:500])

    t0 = time.perf_counter()
    case()
    took = time.perf_counter() - t0
    total = sum(counts.values())
    print(f"{name:16s} {total:7d} cases in {took:6.1f} s ({total / took:7.0f}/s): "
          + ", ".join(f"{k} {v}" for k, v in counts.most_common()), flush=True)
    for f in failures:
        print(f"  FAILURE: {f}")
    return {"cases": total, "seconds": took, "outcomes": dict(counts), "failures": failures}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--decoder", type=int, default=100_000, help="packet-decoder cases")
    p.add_argument("--other", type=int, default=20_000,
                   help="cases each for the mission loader and the .dpomdp parser")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="PATH", default=None, help="also write the results here")
    args = p.parse_args(argv)
    base = Path(tempfile.mkdtemp(prefix="rhodec-fuzz-"))
    results = {
        "messages.decode": run_target(
            "messages.decode", args.decoder, args.seed,
            st.tuples(F.packet_inputs, st.sampled_from(F.KEY_CHOICES), st.booleans()),
            F.decode_target),
        "parse_mission": run_target(
            "parse_mission", args.other, args.seed, st.tuples(F.mission_inputs, st.just(base)),
            F.mission_target),
        "parse_dpomdp": run_target(
            "parse_dpomdp", args.other, args.seed, st.tuples(F.dpomdp_inputs),
            F.dpomdp_target),
    }
    total = sum(int(r["cases"]) for r in results.values())  # type: ignore[call-overload]
    bad = sum(int(r["outcomes"].get("FAILURE", 0)) for r in results.values())  # type: ignore[union-attr]
    print(f"total {total} cases, {bad} failures")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
