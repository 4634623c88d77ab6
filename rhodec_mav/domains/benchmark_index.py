"""The benchmark problems' names and aliases, without their models (start-up time).

Besides the benchmarks (small models written out in :mod:`rhodec_mav.domains.benchmarks`)
the MADP distribution's generated problems are known by their file names and built in code
(:mod:`rhodec_mav.domains.generated`): ``boxPushing`` (and the literal reading
``boxPushing_sz``), ``fireFighting_N_H_F`` (N agents, H houses, F fire levels),
``fireFighting_N_H_F_pos`` (with the agents' positions) and ``fireFightingGraph_N_H_F``
(H = N + 1). :func:`generated_spec` parses such a name.

``rhodec-gcs solve --help`` lists the names and ``solve NAME`` recognises one before anything
heavier than this module is imported; the builders are in :mod:`rhodec_mav.domains.benchmarks`
(``tests/test_cli_lazy.py`` checks that :data:`NAMES` are its ``BENCHMARKS`` keys, in order).
"""

from __future__ import annotations

import re
from typing import NamedTuple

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


#: The generated problems' name patterns (``solve --help``, the error for an unknown target).
GENERATED = ("boxPushing", "fireFighting_N_H_F[_pos]", "fireFightingGraph_N_H_F")
#: The largest N, H or F a generated name may give (the builders refuse big models anyway;
#: this keeps their size arithmetic on small integers).
GENERATED_MAX = 64
_FIRE = re.compile(r"firefighting(graph)?_(\d{1,6})_(\d{1,6})_(\d{1,6})(_pos)?")


class GeneratedSpec(NamedTuple):
    """A generated problem: ``kind`` ``"boxPushing"`` (``flags``: ``reading`` ``"madp"`` or
    ``"sz"``) or ``"fireFighting"`` (``sizes`` = (agents, houses, levels); ``flags``:
    ``positions``, ``graph``); ``name`` is its MADP file name."""

    kind: str
    sizes: tuple[int, ...]
    flags: dict[str, object]
    name: str


def generated_spec(name: str) -> GeneratedSpec | None:
    """What the generated problem ``name`` (case-insensitive) is, else None.

    A name of the fire-fighting pattern with a size above :data:`GENERATED_MAX` raises
    ValueError naming the size (the target is recognised, its size is not allowed).
    """
    key = name.strip().lower()
    if key in ("boxpushing", "boxpushing_sz"):
        reading = "sz" if key.endswith("_sz") else "madp"
        canonical = "boxPushing" + ("_sz" if reading == "sz" else "")
        return GeneratedSpec("boxPushing", (), {"reading": reading}, canonical)
    m = _FIRE.fullmatch(key)
    if m is None:
        return None
    graph, positions = m.group(1) is not None, m.group(5) is not None
    sizes = tuple(int(g) for g in m.group(2, 3, 4))
    if max(sizes) > GENERATED_MAX:
        raise ValueError(f"{name}: agents, houses and fire levels must be at most "
                         f"{GENERATED_MAX}, got {'_'.join(map(str, sizes))}")
    canonical = ("fireFightingGraph" if graph else "fireFighting") + "".join(
        f"_{v}" for v in sizes) + ("_pos" if positions else "")
    return GeneratedSpec("fireFighting", sizes, {"positions": positions, "graph": graph},
                         canonical)
