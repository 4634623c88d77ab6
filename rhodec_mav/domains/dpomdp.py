"""Reader and writer for the MADP toolbox's ``.dpomdp`` Dec-POMDP file format.

The format is documented by ``example.dpomdp`` of the MADP toolbox (Oliehoek et al.); this
module supports every construct it documents. Index conventions are those of
:mod:`rhodec_mav.model`: joint actions / joint observations are flat indices with the **last
agent fastest** (``np.ravel_multi_index``), ``T[a, s, s']``, ``O[a, s', z]``, ``R[s, a]``,
``b0[s]``. Agents are numbered from 0 in error messages, like every index in the package.

Grammar (line-oriented: one entry per line, vectors and matrices start on the next line)::

    file        := header entry*
    header      := "agents:" (COUNT | IDENT+)            # all seven, once, in this order
                   "discount:" NUMBER
                   "values:" ("reward" | "cost")          # cost: R is negated
                   "states:" (COUNT | IDENT+)
                   start
                   "actions:"      NL ((COUNT | IDENT+) NL){n_agents}
                   "observations:" NL ((COUNT | IDENT+) NL){n_agents}
    start       := "start:" NL (vector(|S|) | "uniform")
                 | "start:" (STATE | "uniform" | vector(|S|))   # same-line variants
                 | "start include:" STATE+ | "start exclude:" STATE+   # uniform over a subset
    entry       := "T:" JA ":" S ":" S' ":" NUMBER
                 | "T:" JA ":" S ":" NL vector(|S|)
                 | "T:" JA [":"] NL (matrix(|S| x |S|) | "uniform" | "identity")
                 | "O:" JA ":" S' ":" JO ":" NUMBER
                 | "O:" JA ":" S' ":" NL vector(|JO|)
                 | "O:" JA [":"] NL (matrix(|S| x |JO|) | "uniform")
                 | "R:" JA ":" S ":" S' ":" JO ":" NUMBER
                 | "R:" JA ":" S ":" S' ":" NL vector(|JO|)
                 | "R:" JA ":" S ":" NL matrix(|S| x |JO|)       # rows s', columns jo
    JA, JO      := "*" | INDEX (joint index) | COMPONENT{n_agents}
    COMPONENT   := "*" | INDEX | IDENT                 # that agent's action / observation
    S, S', STATE:= "*" | INDEX | IDENT                 # ("*" not in start)
    vector(n)   := NUMBER{n} NL ;  matrix(r x c) := vector(c){r}
    IDENT       := [A-Za-z][A-Za-z0-9_-]* ;  INDEX := [0-9]+
    NUMBER      := [+-]?(digits[.digits] | .digits)([eE][+-]?digits)?

A ``# ...`` comment runs to the end of its line; blank lines are ignored. A count ``k`` names
the items ``s0..``, ``a0..``, ``z0..`` (the model's defaults) and agents ``agent0..``.
Later entries override earlier ones; entries never set are 0. ``uniform`` is 1/|S| for T,
1/|JO| for O; the matrix rows are indexed by s (T) or s' (O, R).

The model keeps only R[s, a]; a reward that depends on the end-state or the joint observation
is reduced exactly by expectation, R(s, a) = Σ_{s', z} T[a, s, s'] O[a, s', z] R(s, a, s', z),
after the whole file is read (a block R(s, a, ·, ·) that is constant is just that constant).

:func:`parse_dpomdp` does no probability validation (``example.dpomdp`` itself is syntactically
valid but not a distribution); :meth:`ParsedDPOMDP.to_model` validates. Every malformed input
raises :class:`DPOMDPError` ``"{source}:{line}: {what}"``. With ``strict=False`` an entry whose
numeric index is out of range is skipped with a warning instead (``example.dpomdp`` has five:
it writes ``1 2`` for a joint action although the second agent has only two actions).

:func:`dumps_dpomdp` / :func:`write_dpomdp` write an explicit file (named items, one T and one
O matrix per joint action, one R line per (joint action, state), floats as ``repr``) that reads
back bit-identically.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from rhodec_mav.domains.dpomdp_format import (  # noqa: F401  (the constants re-exported)
    _IDENT,
    HEADER_KEYS,
    MAX_COUNT,
    MAX_TENSOR_ENTRIES,
    DPOMDPError,
    ParsedDPOMDP,
)
from rhodec_mav.domains.dpomdp_parser import _Parser
from rhodec_mav.domains.dpomdp_runs import mapped_ascii
from rhodec_mav.domains.dpomdp_scan import BulkFallback
from rhodec_mav.model import RhoDecPOMDP

__all__ = [
    "DPOMDPError",
    "ParsedDPOMDP",
    "dumps_dpomdp",
    "parse_dpomdp",
    "read_dpomdp",
    "write_dpomdp",
]


def parse_dpomdp(
    text: str | bytes, source: str = "<string>", *, strict: bool = True
) -> ParsedDPOMDP:
    """Parse ``.dpomdp`` text (no probability validation; see the module docstring); bytes
    are read as UTF-8 (so is an ``mmap`` of them, :func:`read_dpomdp_text`).

    Tensors are ``T[a, s, s']``, ``O[a, s', z]``, ``R[s, a]``, ``b0[s]`` with joint indices
    last agent fastest; a big file whose every T entry is a scalar ``T: a : s : s' : p``
    gives T in CSR (``T_sparse``; ``parsed.T`` densifies it on first access,
    :mod:`.dpomdp_sparse_t`). ``source`` prefixes error messages. With ``strict=False``
    entries whose numeric index is out of range are skipped and listed in ``warnings``.
    Raises :class:`DPOMDPError`.
    """
    parser = _Parser(text, source, strict)
    if not parser.bulk:
        return parser.parse()
    try:
        return parser.parse()
    except (DPOMDPError, BulkFallback):
        # the line-by-line reading is the reference: its result, or its error
        return _Parser(text, source, strict, bulk=False).parse()


#: Largest .dpomdp file read (bytes), checked before reading (``/dev/zero`` is refused).
MAX_DPOMDP_BYTES = 256 * 1024 * 1024


def read_dpomdp_text(path: Path, *, ascii_bytes: bool = False,
                     mapped: bool = False) -> str | bytes:
    """The UTF-8 text of a .dpomdp file of at most :data:`MAX_DPOMDP_BYTES` (DPOMDPError
    otherwise); a missing or unreadable file raises the OSError.

    Parameters
    ----------
    ascii_bytes
        An ASCII file is returned as its bytes (which :func:`parse_dpomdp` reads without
        decoding them).
    mapped
        With ``ascii_bytes``, a big ASCII file is returned as a read-only ``mmap`` of it
        (:func:`.dpomdp_runs.mapped_ascii`): no copy, but a file truncated by another
        process while it is parsed ends the process with SIGBUS. Opt-in, for one-shot
        commands (``rhodec-gcs solve``); a long-running process (a mission's ground
        station) reads a copy."""
    with open(path, "rb") as fh:
        if (ascii_bytes and mapped
                and (mapped_file := mapped_ascii(fh, MAX_DPOMDP_BYTES)) is not None):
            return mapped_file  # a big ASCII file: mapped, not copied (dpomdp_runs)
        data = fh.read(MAX_DPOMDP_BYTES + 1)
    if len(data) > MAX_DPOMDP_BYTES:
        raise DPOMDPError(path.name, 1, f"larger than {MAX_DPOMDP_BYTES >> 20} MiB; refused")
    if ascii_bytes and data.isascii():
        return data
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DPOMDPError(path.name, 1, f"not UTF-8 text ({exc.reason})") from None


def read_dpomdp(path: str | Path, *, strict: bool = True, **to_model_kwargs: Any) -> RhoDecPOMDP:
    """Read and validate a ``.dpomdp`` file; the model is named after the file stem.

    ``to_model_kwargs`` go to :meth:`ParsedDPOMDP.to_model` (``name``, ``alpha``,
    ``discount``, ``uncertainty``, ``objective``). Raises :class:`DPOMDPError`.
    """
    path = Path(path)
    text = read_dpomdp_text(path, ascii_bytes=True)
    parsed = parse_dpomdp(text, source=path.name, strict=strict)
    to_model_kwargs.setdefault("name", path.stem)
    return parsed.to_model(**to_model_kwargs)


# ---- writing -------------------------------------------------------------------------------


def _check_names(names: Sequence[str], what: str) -> None:
    seen: set[str] = set()
    for name in names:
        if not _IDENT.match(name):
            raise ValueError(
                f"{what} name {name!r} cannot be written to .dpomdp: names are a "
                "letter followed by letters, digits, '-' or '_'"
            )
        if name in seen:
            raise ValueError(f"{what} name {name!r} is not unique; .dpomdp needs distinct names")
        seen.add(name)


def _floats(values: np.ndarray) -> str:
    return " ".join(map(repr, np.asarray(values, dtype=float).tolist()))


def dumps_dpomdp(
    model: RhoDecPOMDP, *, form: str = "matrix", reward_next: np.ndarray | None = None
) -> str:
    """The model as explicit ``.dpomdp`` text (``values: reward``, floats as ``repr``).

    Writes the model's names, the start vector, then with ``form="matrix"`` one T matrix
    (rows s, columns s') and one O matrix (rows s', columns joint observation) per joint
    action, and one ``R: <joint action> : <s> : * : * : <reward>`` line per (joint action,
    state); joint actions are written by their individual names. With ``form="sparse"``
    (the layout of MADP's generated files) one ``T: a : s : s' : p`` / ``O: a : s' : z : p``
    line per non-zero entry, and, if ``reward_next[a, s, s']`` is given, one
    ``R: a : s : s' : * : r`` line per (a, s, s') instead of R(s, a) (it must have
    Σ_{s'} T r = R; the reader reduces it back, equal up to rounding) — past
    :data:`REWARD_ALL_CELLS_MAX` cells only for the (a, s, s') with T[a, s, s'] > 0. A
    sparse T (``model.T_sparse``) is written from its stored entries, never densified.
    ``alpha``, the uncertainty function and the objective are not part of the format.
    Raises ValueError for names that are not valid ``.dpomdp`` identifiers or a bad form.
    """
    if form not in ("matrix", "sparse"):
        raise ValueError(f"form must be 'matrix' or 'sparse', got {form!r}")
    state_names = tuple(model.state_names or ())
    action_names = tuple(model.action_names or ())
    obs_names = tuple(model.observation_names or ())
    _check_names(state_names, "state")
    for i, names in enumerate(action_names):
        _check_names(names, f"agent {i} action")
    for i, names in enumerate(obs_names):
        _check_names(names, f"agent {i} observation")
    title = " ".join(str(model.name).split())
    out = [
        f"# {title}: written by rhodec_mav.domains.dpomdp",
        "# joint actions and observations: last agent fastest; T/O matrices rows s, columns s'/jo",
        f"agents: {model.n_agents}",
        f"discount: {float(model.discount)!r}",
        "values: reward",
        f"states: {' '.join(state_names)}",
        "start:",
        _floats(model.b0),
        "actions:",
        *(" ".join(names) for names in action_names),
        "observations:",
        *(" ".join(names) for names in obs_names),
    ]
    joint = [" ".join(c) for c in itertools.product(*action_names)]
    if form == "sparse":
        _sparse_entries(model, out, joint, state_names, obs_names, reward_next)
        return "\n".join(out) + "\n"
    for a, ja in enumerate(joint):
        out.append(f"T: {ja} :")
        out.extend(_floats(row) for row in model.T[a])
    for a, ja in enumerate(joint):
        out.append(f"O: {ja} :")
        out.extend(_floats(row) for row in model.O[a])
    R = model.R.tolist()
    for a, ja in enumerate(joint):
        for s, sname in enumerate(state_names):
            out.append(f"R: {ja} : {sname} : * : * : {float(R[s][a])!r}")
    return "\n".join(out) + "\n"


def _positive_entries(model: RhoDecPOMDP, key: str) -> tuple[np.ndarray, np.ndarray]:
    """The entries P[a, i, j] > 0 of T (``key="T"``) or O, in row-major (a, i, j) order:
    ``(idx, values)`` with ``idx`` of shape (k, 3). A CSR T (``model.T_sparse``) is read
    as such, never densified."""
    sp = model.T_sparse if key == "T" else None
    if sp is None:
        P = model.T if key == "T" else model.O
        nz = np.argwhere(P > 0.0)
        return nz, P[tuple(nz.T)]
    A, S, _ = sp.shape
    rows = np.repeat(np.arange(A * S), np.diff(sp.indptr))
    keep = sp.data > 0.0  # (CSR columns increase within a row: row-major order)
    rows = rows[keep]
    return np.stack([rows // S, rows % S, sp.indices[keep]], axis=1), sp.data[keep]


#: A model of at most this many (a, s, s') cells gets one ``R: a : s : s' : * : r`` line per
#: cell from :func:`dumps_dpomdp` (``form="sparse"``, ``reward_next``, MADP's layout); a
#: bigger one only for the cells with T[a, s, s'] > 0 (the others weigh 0 in R(s, a)).
REWARD_ALL_CELLS_MAX = 1 << 22


def _sparse_entries(
    model: RhoDecPOMDP,
    out: list[str],
    joint: list[str],
    state_names: tuple[str, ...],
    obs_names: tuple[tuple[str, ...], ...],
    reward_next: np.ndarray | None,
) -> None:
    jo = [" ".join(c) for c in itertools.product(*obs_names)]
    t_nz: np.ndarray | None = None
    for key, cols in (("T", state_names), ("O", jo)):
        nz, values = _positive_entries(model, key)
        if key == "T":
            t_nz = nz
        for (a, s, t), v in zip(nz.tolist(), values.tolist(), strict=True):
            out.append(f"{key}: {joint[a]} : {state_names[s]} : {cols[t]} : {v!r}")
    if reward_next is None:
        R = model.R.tolist()
        for a, ja in enumerate(joint):
            for s, sname in enumerate(state_names):
                out.append(f"R: {ja} : {sname} : * : * : {float(R[s][a])!r}")
        return
    A, S = model.n_joint_actions, model.n_states
    r_all = np.asarray(reward_next, dtype=float)  # (a broadcast view stays one)
    if A * S * S > REWARD_ALL_CELLS_MAX:  # the cells T > 0 only, (a, s, s') in order
        assert t_nz is not None
        rv = r_all[tuple(t_nz.T)].tolist()
        out.extend(f"R: {joint[a]} : {state_names[s]} : {state_names[t]} : * : {v!r}"
                   for (a, s, t), v in zip(t_nz.tolist(), rv, strict=True))
        return
    r = r_all.tolist()
    for a, ja in enumerate(joint):
        for s, sname in enumerate(state_names):
            row = r[a][s]
            out.extend(
                f"R: {ja} : {sname} : {tname} : * : {row[t]!r}"
                for t, tname in enumerate(state_names)
            )


def write_dpomdp(
    model: RhoDecPOMDP, path_or_file: str | Path | IO[str], *, form: str = "matrix"
) -> None:
    """Write :func:`dumps_dpomdp` ``(model, form=form)`` to a path or an open text file."""
    text = dumps_dpomdp(model, form=form)
    if hasattr(path_or_file, "write"):
        path_or_file.write(text)  # type: ignore[union-attr]
        return
    with open(path_or_file, "w", encoding="utf-8", newline="\n") as fh:  # type: ignore[arg-type]
        fh.write(text)
