"""The benchmark problems' names and aliases, without their models (start-up time).

``rhodec-gcs solve --help`` lists the names and ``solve NAME`` recognises one before anything
heavier than this module is imported; the builders are in :mod:`rhodec_mav.domains.benchmarks`
(``tests/test_cli_lazy.py`` checks that :data:`NAMES` are its ``BENCHMARKS`` keys, in order).
"""

from __future__ import annotations

#: The benchmark names (the MADP file stems), in the order of ``benchmarks.BENCHMARKS``.
NAMES = ("dectiger", "broadcastChannel", "recycling", "GridSmall", "2generals", "prisoners")
#: Other spellings accepted (case-insensitive) → the name.
ALIASES = {
    "tiger": "dectiger",
    "dec-tiger": "dectiger",
    "broadcast": "broadcastChannel",
    "broadcast-channel": "broadcastChannel",
    "meeting": "GridSmall",
    "grid": "GridSmall",
    "twogenerals": "2generals",
    "two-generals": "2generals",
    "recycling-robots": "recycling",
}


def benchmark_names() -> tuple[str, ...]:
    """The benchmark names, in the order of ``benchmarks.BENCHMARKS``."""
    return NAMES


def canonical_name(name: str) -> str | None:
    """The benchmark that ``name`` names (case-insensitive, or an alias), else None."""
    key = name.strip().lower()
    for n in NAMES:
        if n.lower() == key:
            return n
    return ALIASES.get(key)


def is_benchmark(name: str) -> bool:
    """Whether ``name`` (case-insensitive, or an alias such as ``tiger``) is a benchmark."""
    return canonical_name(name) is not None
