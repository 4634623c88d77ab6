"""The ``.dpomdp`` parser (:class:`_Parser`, the grammar is in :mod:`.dpomdp`): one pass over
the significant lines into a :class:`.dpomdp_format.ParsedDPOMDP`; used by
:func:`.dpomdp.parse_dpomdp`."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from rhodec_mav.domains.dpomdp_bulk import (
    GENERAL,
    SCALAR_KINDS,
    OutcomeBlocks,
    RewardRecords,
    ScalarEntries,
    assign_scalars,
    floats,
    quick_field,
    reduce_rewards,
)
from rhodec_mav.domains.dpomdp_fastscan import open_scan
from rhodec_mav.domains.dpomdp_format import (
    _HEADER_ORDER,
    _IDENT,
    _INDEX,
    _KEY,
    HEADER_KEYS,
    MAX_COUNT,
    DPOMDPError,
    ParsedDPOMDP,
    _is_number,
    _listing,
    _OutOfRange,
)
from rhodec_mav.domains.dpomdp_scan import BulkEntries, significant_lines
from rhodec_mav.domains.dpomdp_sparse_t import TransitionEntries, assign_entry, check_sizes


class _Parser:
    """One pass over the significant lines; builds a :class:`ParsedDPOMDP`."""

    def __init__(self, text: str | bytes, source: str, strict: bool, bulk: bool = True) -> None:
        self.source = source
        self.strict = strict
        self.scan = open_scan(text) if bulk else None
        self.bulk = self.scan is not None
        if self.scan is not None:
            self.lines, self.last_line = self.scan.lines, self.scan.last_line
        else:
            text = text if isinstance(text, str) else text[:].decode("utf-8")  # (or an mmap)
            self.lines = significant_lines(text)
            self.last_line = max(1, len(text.splitlines()))
        self.pos = 0
        self.warnings: list[str] = []
        self._cache: dict[tuple[str, str], tuple[int, ...]] = {}

    # -- helpers ------------------------------------------------------------------------
    def err(self, line: int, what: str) -> DPOMDPError:
        return DPOMDPError(self.source, line, what)

    def next_line(self) -> tuple[int, str] | None:
        if self.pos >= len(self.lines):
            return None
        item = self.lines[self.pos]
        self.pos += 1
        return item

    def peek_line(self) -> tuple[int, str] | None:
        return self.lines[self.pos] if self.pos < len(self.lines) else None

    def number(self, token: str, line: int, what: str) -> float:
        if not _is_number(token):
            raise self.err(line, f"{what}: {token!r} is not a number")
        return float(token)

    def numbers(self, tokens: list[str], line: int, what: str) -> np.ndarray:
        out = floats(tokens)
        if out is not None:
            return out
        for tok in tokens:
            if not _is_number(tok):
                raise self.err(line, f"{what}: {tok!r} is not a number")
        raise AssertionError("unreachable: every token is a number")  # pragma: no cover

    def names_or_count(
        self, tokens: list[str], line: int, what: str, prefix: str
    ) -> tuple[str, ...]:
        if not tokens:
            raise self.err(line, f"expected the number of {what} or their names, found nothing")
        if len(tokens) == 1 and _INDEX.match(tokens[0]):
            count = int(tokens[0])
            if count < 1:
                raise self.err(line, f"the number of {what} must be at least 1, got {count}")
            if count > MAX_COUNT:
                raise self.err(line, f"{count} {what} is more than this reader accepts "
                               f"({MAX_COUNT})")
            return tuple(f"{prefix}{k}" for k in range(count))
        seen: dict[str, int] = {}
        for k, tok in enumerate(tokens):
            if not _IDENT.match(tok):
                raise self.err(
                    line,
                    f"{tok!r} is not a valid name for {what} (expected a count, or "
                    "names: a letter followed by letters, digits, '-' or '_')",
                )
            if tok in seen:
                raise self.err(
                    line, f"duplicate name {tok!r} in {what} (positions {seen[tok]} and {k})"
                )
            seen[tok] = k
        return tuple(tokens)

    # -- header -------------------------------------------------------------------------
    def header_line(self, key: str) -> tuple[int, str, str | None]:
        item = self.next_line()
        if item is None:
            raise self.err(
                self.last_line,
                f"unexpected end of file: expected '{key}:' "
                f"(the header is {_HEADER_ORDER}, in this order)",
            )
        no, text = item
        m = _KEY.match(text)
        found = m.group(1) if m else None
        if found != key:
            if found in HEADER_KEYS:
                what = (
                    f"header entry '{found}:' is out of order: expected '{key}:' here "
                    f"(the header is {_HEADER_ORDER}, each once, in this order)"
                )
            elif found in ("T", "O", "R"):
                what = (
                    f"'{found}:' entry before the header is complete: expected '{key}:' "
                    f"(the header is {_HEADER_ORDER}, in this order)"
                )
            else:
                what = (
                    f"expected '{key}: ...', found {text!r} "
                    f"(the header is {_HEADER_ORDER}, in this order)"
                )
            raise self.err(no, what)
        assert m is not None
        qualifier = m.group(2)
        if qualifier is not None and not (key == "start" and qualifier in ("include", "exclude")):
            allowed = (
                "'start:', 'start include:' or 'start exclude:'" if key == "start" else f"'{key}:'"
            )
            raise self.err(no, f"unexpected {qualifier!r} in {text!r} (expected {allowed})")
        return no, text[m.end() :].strip(), qualifier

    def per_agent_lines(
        self, key: str, no: int, rest: str, n_agents: int, prefix: str, noun: str
    ) -> tuple[tuple[str, ...], ...]:
        if rest:
            raise self.err(
                no,
                f"put the {noun}s of each agent on its own line after '{key}:' "
                f"({n_agents} lines: a count or a list of names each), found {rest!r}",
            )
        out = []
        for i in range(n_agents):
            item = self.peek_line()
            if item is None or ":" in item[1]:
                at = item[0] if item is not None else self.last_line
                found = repr(item[1]) if item is not None else "end of file"
                raise self.err(
                    at,
                    f"expected {n_agents} lines after '{key}:' (one per agent, a "
                    f"count or names), found {i} before {found}",
                )
            self.pos += 1
            out.append(
                self.names_or_count(item[1].split(), item[0], f"{noun}s of agent {i}", prefix)
            )
        return tuple(out)

    def parse_start(
        self, no: int, rest: str, qualifier: str | None, states: tuple[str, ...]
    ) -> np.ndarray:
        S = len(states)
        b0 = np.zeros(S)
        if qualifier is not None:
            tokens = rest.split()
            if not tokens:
                raise self.err(
                    no, f"'start {qualifier}:' needs a list of states (names or indices)"
                )
            chosen = np.zeros(S, dtype=bool)
            for tok in tokens:
                chosen[self.state(tok, no, "state", wildcard=False)[0]] = True
            if qualifier == "exclude":
                chosen = ~chosen
                if not chosen.any():
                    raise self.err(no, "'start exclude:' excludes every state")
            b0[chosen] = 1.0 / chosen.sum()
            return b0
        line = no
        if not rest:
            item = self.next_line()
            if item is None:
                raise self.err(
                    self.last_line,
                    "unexpected end of file: expected the start "
                    f"distribution ({S} numbers or 'uniform') after 'start:'",
                )
            line, rest = item
            if rest == "uniform":
                return np.full(S, 1.0 / S)
            tokens = rest.split()
            if len(tokens) != S or ":" in rest:
                raise self.err(
                    line,
                    f"expected the start distribution after 'start:': {S} numbers "
                    f"(one per state) or 'uniform', found {rest!r}",
                )
            return self.numbers(tokens, line, "start distribution")
        if rest == "uniform":
            return np.full(S, 1.0 / S)
        tokens = rest.split()
        if len(tokens) == 1:
            tok = tokens[0]
            if _is_number(tok) and not _INDEX.match(tok):
                raise self.err(
                    no,
                    f"'start: {tok}': expected a state name or index; "
                    "a probability vector goes on the next line after 'start:'",
                )
            b0[self.state(tok, no, "start state", wildcard=False)[0]] = 1.0
            return b0
        if len(tokens) == S and all(_is_number(t) for t in tokens):
            return self.numbers(tokens, no, "start distribution")
        raise self.err(
            no,
            f"'start: {rest}': expected one state (name or index), 'uniform', or "
            f"{S} probabilities; use 'start include:' for a uniform subset",
        )

    # -- indices ------------------------------------------------------------------------
    def state(self, text: str, line: int, role: str, wildcard: bool = True) -> tuple[int, ...]:
        key = ("s", text)
        hit = self._cache.get(key)
        if hit is not None and (wildcard or text != "*"):
            return hit
        tokens = text.split()
        S = len(self.states)
        alternatives = lambda: (  # noqa: E731  (messages only: it lists every state)
            f"one of: {_listing(self.states)} or an index 0..{S - 1}" + ", or '*'" * wildcard)
        if len(tokens) != 1:
            found = "nothing" if not tokens else repr(text.strip())
            raise self.err(line, f"expected one {role} ({alternatives()}), found {found}")
        tok = tokens[0]
        if tok in self.state_index:
            out: tuple[int, ...] = (self.state_index[tok],)
        elif tok == "*" and wildcard:
            out = tuple(range(S))
        elif _INDEX.match(tok):
            k = int(tok)
            if k >= S:
                raise _OutOfRange(
                    self.source, line, f"{role} index {k} is out of range (expected 0..{S - 1})"
                )
            out = (k,)
        else:
            raise self.err(line, f"unknown {role} {tok!r} (expected {alternatives()})")
        self._cache[key] = out
        return out

    def joint(self, text: str, line: int, kind: str) -> tuple[int, ...]:
        key = (kind, text)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        if kind == "a":
            sizes, names, lookup, noun = (
                self.n_actions,
                self.action_names,
                self.action_index,
                "action",
            )
        else:
            sizes, names, lookup, noun = self.n_obs, self.obs_names, self.obs_index, "observation"
        n = len(sizes)
        total = math.prod(sizes)
        tokens = text.split()
        forms = (
            f"one {noun} per agent (names, indices or '*'), a joint {noun} index "
            f"0..{total - 1}, or '*'"
        )
        if not tokens:
            raise self.err(line, f"missing joint {noun} (expected {forms})")
        if tokens == ["*"]:
            out: tuple[int, ...] = tuple(range(total))
        elif len(tokens) == n:
            per: list[Sequence[int]] = []
            for i, tok in enumerate(tokens):
                expected = lambda i=i: (  # noqa: E731
                    f"one of: {_listing(names[i])} or an index 0..{sizes[i] - 1}")
                if tok == "*":
                    per.append(range(sizes[i]))
                elif _INDEX.match(tok):
                    k = int(tok)
                    if k >= sizes[i]:
                        raise _OutOfRange(self.source, line, f"{noun} index {k} is out of "
                                          f"range for agent {i} (expected {expected()})")
                    per.append((k,))
                elif tok in lookup[i]:
                    per.append((lookup[i][tok],))
                else:
                    raise self.err(
                        line, f"unknown {noun} {tok!r} for agent {i} (expected {expected()})"
                    )
            out = tuple(int(np.ravel_multi_index(c, sizes)) for c in itertools.product(*per))
        elif len(tokens) == 1 and _INDEX.match(tokens[0]):
            k = int(tokens[0])
            if k >= total:
                raise _OutOfRange(
                    self.source,
                    line,
                    f"joint {noun} index {k} is out of range (expected 0..{total - 1})",
                )
            out = (k,)
        else:
            raise self.err(
                line,
                f"joint {noun} {text.strip()!r} has {len(tokens)} component(s) but "
                f"there are {n} agents (expected {forms})",
            )
        self._cache[key] = out
        return out

    # -- data blocks --------------------------------------------------------------------
    def data_line(self, entry_no: int, entry: str, what: str) -> tuple[int, str]:
        item = self.next_line()
        if item is None:
            raise self.err(
                entry_no, f"unexpected end of file: {entry!r} needs {what} on the next line(s)"
            )
        return item

    def line_numbers(self, no: int, text: str) -> np.ndarray | None:
        """The numbers of a data line (None if it is not one), from the bulk scan if there."""
        got = self.scan.numbers(no) if self.scan is not None else None
        return got if got is not None else (floats(text.split()) if ":" not in text else None)

    def row(self, entry_no: int, entry: str, n: int, unit: str) -> tuple[int, np.ndarray]:
        no, text = self.data_line(entry_no, entry, f"{n} numbers (one per {unit})")
        data = self.line_numbers(no, text)
        if data is None:
            raise self.err(
                no,
                f"expected {n} numbers (one per {unit}) for {entry!r} "
                f"(line {entry_no}), found {text!r}",
            )
        if len(data) != n:
            raise self.err(
                no,
                f"expected {n} numbers (one per {unit}) for {entry!r} "
                f"(line {entry_no}), found {len(data)}",
            )
        return no, data

    def matrix(
        self,
        entry_no: int,
        entry: str,
        rows: int,
        cols: int,
        row_unit: str,
        col_unit: str,
        keywords: tuple[str, ...],
    ) -> str | np.ndarray:
        shape = f"a {rows} x {cols} matrix ({row_unit} x {col_unit})"
        if keywords:
            shape += " or " + " / ".join(repr(k) for k in keywords)
        first = self.peek_line()
        if first is None:
            raise self.err(
                entry_no, f"unexpected end of file: {entry!r} needs {shape} on the next line(s)"
            )
        if first[1] in keywords:
            self.pos += 1
            return first[1]
        if self.scan is not None and (block := self.scan.block(self.lines, self.pos, rows, cols)
                                      ) is not None:
            self.pos += rows
            return block
        out = np.empty((rows, cols))
        for r in range(rows):
            item = self.next_line()
            if item is None:
                raise self.err(
                    entry_no,
                    f"unexpected end of file: the matrix of {entry!r} is "
                    f"truncated after {r} of {rows} rows (expected {shape})",
                )
            no, text = item
            data = self.line_numbers(no, text)
            if data is None:
                pre = f"row {r + 1} of {rows} of " if r else ""
                raise self.err(
                    no, f"expected {pre}{shape} for {entry!r} (line {entry_no}), found {text!r}"
                )
            if len(data) != cols:
                raise self.err(
                    no,
                    f"row {r + 1} of the matrix of {entry!r} (line {entry_no}) has "
                    f"{len(data)} numbers, expected {cols} (one per {col_unit})",
                )
            out[r] = data
        return out

    # -- entries ------------------------------------------------------------------------
    _FIELDS: dict[str, tuple[tuple[str, str], ...]] = {
        "T": (("a", "joint action"), ("s", "start-state"), ("s", "end-state")),
        "O": (("a", "joint action"), ("s", "end-state"), ("z", "joint observation")),
        "R": (
            ("a", "joint action"),
            ("s", "start-state"),
            ("s", "end-state"),
            ("z", "joint observation"),
        ),
    }
    _VALUE = {"T": "probability", "O": "probability", "R": "reward"}

    def entry(self, key: str, no: int, text: str, rest: str) -> None:
        spec = self._FIELDS[key]
        full = len(spec)
        form = (
            f"'{key}: " + " : ".join(f"<{name}>" for _, name in spec) + f" : <{self._VALUE[key]}>'"
        )
        parts = rest.split(":")
        if len(parts) == 1:
            fields, value = parts, None
        else:
            fields, value = parts[:-1], (parts[-1].strip() or None)
        nf = len(fields)
        if nf > full:
            raise self.err(no, f"too many ':'-separated fields in {text!r} (expected {form})")
        min_fields = full - 2 if key != "R" else 2
        if value is not None and nf != full:
            tokens = value.split()
            if value in ("uniform", "identity"):
                what = f"{value!r} goes on the next line, after {text[: -len(value)].strip()!r}"
            elif nf == full - 1 and len(tokens) >= 2 and _is_number(tokens[-1]):
                what = f"missing ':' before the number {tokens[-1]!r} (expected {form})"
            else:
                what = (
                    f"{text!r} has {nf} field(s) before the value, expected {full} (as in {form})"
                )
            raise self.err(no, what)
        if value is None and nf < min_fields:
            raise self.err(
                no,
                f"{text!r} gives {nf} field(s); '{key}:' needs at least "
                f"{min_fields} (as in {form}, or the row / matrix forms)",
            )
        try:
            idx = [
                self.field_indices(kind, fields[k], no, name)
                for k, (kind, name) in enumerate(spec[:nf])
            ]
        except _OutOfRange as exc:
            if self.strict:
                raise
            self.skip_data(key, no, text, nf, full, value is not None)
            self.warnings.append(f"{exc} (entry skipped)")
            return
        S, Z = len(self.states), self.O.shape[2]
        if value is not None:
            v = self.number(value, no, f"{text!r}: the {self._VALUE[key]}")
            self.assign(key, idx, v, no)
        elif nf == full:
            line, data = self.row(no, text, 1, self._VALUE[key])
            self.assign(key, idx, float(data[0]), no)
        elif nf == full - 1:
            n = S if key == "T" else Z
            _, data = self.row(no, text, n, "end-state" if key == "T" else "joint observation")
            self.assign(key, idx, data, no)
        else:
            if key == "T":
                m = self.matrix(no, text, S, S, "start-state", "end-state", ("uniform", "identity"))
                if isinstance(m, str):
                    m = np.full((S, S), 1.0 / S) if m == "uniform" else np.eye(S)
            elif key == "O":
                m = self.matrix(no, text, S, Z, "end-state", "joint observation", ("uniform",))
                if isinstance(m, str):
                    m = np.full((S, Z), 1.0 / Z)
            else:
                m = self.matrix(no, text, S, Z, "end-state", "joint observation", ())
                assert not isinstance(m, str)
            self.assign(key, idx, m, no)

    def field_indices(self, kind: str, text: str, line: int, role: str) -> tuple[int, ...]:
        if kind == "s":
            return self.state(text, line, role)
        return self.joint(text, line, kind)

    def skip_data(self, key: str, no: int, text: str, nf: int, full: int, inline: bool) -> None:
        """Consume the data lines of an entry that is being skipped (strict=False)."""
        if inline:
            return
        S, Z = len(self.states), self.O.shape[2]
        if nf == full:
            self.row(no, text, 1, self._VALUE[key])
        elif nf == full - 1:
            self.row(
                no, text, S if key == "T" else Z, "end-state" if key == "T" else "joint observation"
            )
        else:
            cols = S if key == "T" else Z
            keywords = {"T": ("uniform", "identity"), "O": ("uniform",), "R": ()}[key]
            self.matrix(no, text, S, cols, "row", "column", keywords)

    def assign(
        self, key: str, idx: list[tuple[int, ...]], value: float | np.ndarray, line: int
    ) -> None:
        if key == "T":  # kept sparse while each T entry sets one cell (dpomdp_sparse_t)
            self.T.assign(idx, value, line)
        elif key == "O":
            assign_entry(self.O, self.O_lines, idx, value, line)
        else:
            self.rewards.add_entry(idx, value, len(self.states), self.O.shape[2])

    # -- fast path for single-line scalar entries ----------------------------------------
    def _scalar_field(self, kind: str, text: str) -> int:
        """One field of a scalar entry: k, -1 for every item, GENERAL for a subset or an
        invalid field (the entry then takes the general path, which reports it)."""
        if (k := quick_field(self, kind, text)) is not None:
            return k
        try:
            got = self.field_indices(kind, text, 0, "field")
        except DPOMDPError:
            return GENERAL
        size = len(self.states) if kind == "s" else (
            self.O.shape[0] if kind == "a" else self.O.shape[2]
        )
        return got[0] if len(got) == 1 else (-1 if len(got) == size else GENERAL)

    def flush(self, upto: int) -> None:
        """Apply the fast entries before body index ``upto`` (file order within T, O, R)."""
        for key in SCALAR_KINDS:
            ids, v, nos = self.scalars.take(key, upto)
            if not len(v):
                continue
            if key == "R":
                self.rewards.add_block(ids[0], ids[1], ids[2], ids[3], v)
            else:
                rows = getattr(self.scalars, "rows", {}).get(key)
                if key == "T":
                    self.T.add(ids, v, nos, rows)
                else:
                    assign_scalars(self.O, self.O_lines, ids, v, nos, rows)

    # -- driver -------------------------------------------------------------------------
    def parse(self) -> ParsedDPOMDP:
        no, rest, _ = self.header_line("agents")
        agent_names = self.names_or_count(rest.split(), no, "agents", "agent")
        n_agents = len(agent_names)
        no, rest, _ = self.header_line("discount")
        tokens = rest.split()
        if len(tokens) != 1:
            raise self.err(no, f"expected one number after 'discount:', found {rest!r}")
        discount = self.number(tokens[0], no, "discount")
        discount_line = no
        no, rest, _ = self.header_line("values")
        if rest not in ("reward", "cost"):
            raise self.err(no, f"expected 'values: reward' or 'values: cost', found {rest!r}")
        values = rest
        no, rest, _ = self.header_line("states")
        self.states = self.names_or_count(rest.split(), no, "states", "s")
        self.state_index = {name: k for k, name in enumerate(self.states)}
        no, rest, qualifier = self.header_line("start")
        start_line = no
        b0 = self.parse_start(no, rest, qualifier, self.states)
        no, rest, _ = self.header_line("actions")
        self.action_names = self.per_agent_lines("actions", no, rest, n_agents, "a", "action")
        no, rest, _ = self.header_line("observations")
        self.obs_names = self.per_agent_lines(
            "observations", no, rest, n_agents, "z", "observation"
        )
        self.n_actions = tuple(len(x) for x in self.action_names)
        self.n_obs = tuple(len(x) for x in self.obs_names)
        self.action_index = [{nm: k for k, nm in enumerate(x)} for x in self.action_names]
        self.obs_index = [{nm: k for k, nm in enumerate(x)} for x in self.obs_names]
        S, A, Z = len(self.states), math.prod(self.n_actions), math.prod(self.n_obs)
        t_limit = check_sizes(A, S, Z, self.source, no)  # only the dense part counts
        self.O = np.zeros((A, S, Z))
        self.T_lines = np.zeros((A, S), dtype=np.int64)
        self.T = TransitionEntries(A, S, self.T_lines, t_limit, self.source)
        self.O_lines = np.zeros((A, S), dtype=np.int64)
        self.rewards = RewardRecords()
        self.body_start = self.pos
        self.scalars: ScalarEntries | BulkEntries
        if self.scan is not None:
            self.lines, self.scalars = self.scan.entries(
                self.lines, self.pos, self._scalar_field, self.O.shape[1:]
            )
        else:
            self.scalars = ScalarEntries(
                self.lines[self.pos :], self._scalar_field, self.source, self._VALUE
            )

        while True:
            b = self.scalars.next_general(self.pos - self.body_start)
            self.pos = self.body_start + b
            item = self.next_line()
            if item is None:
                break
            self.flush(b)
            no, text = item
            m = _KEY.match(text)
            if m is None or m.group(2) is not None:
                tokens = text.split()
                if tokens and all(_is_number(t) for t in tokens):
                    raise self.err(
                        no,
                        f"unexpected numbers {text!r}: expected an entry 'T:', 'O:' "
                        "or 'R:' (more rows than the row / matrix above needs?)",
                    )
                raise self.err(no, f"expected an entry 'T:', 'O:' or 'R:', found {text!r}")
            key = m.group(1)
            if key in HEADER_KEYS:
                raise self.err(
                    no,
                    f"'{key}:' may appear only once, in the header "
                    f"({_HEADER_ORDER}, in this order)",
                )
            if key not in self._FIELDS:
                raise self.err(no, f"unknown keyword {key!r} (expected 'T:', 'O:' or 'R:')")
            self.entry(key, no, text, text[m.end() :])
            if self.scan is not None:
                self.scalars.check_block(b, self.pos - self.body_start)

        self.flush(len(self.lines))
        T = self.T.result()  # dense, or CSR if every T entry set one cell
        R, detail = reduce_rewards(self.rewards, T, self.O)
        sign = -1.0 if values == "cost" else 1.0
        if values == "cost":
            R = -R
        keys = sorted(detail)
        outcome = OutcomeBlocks(
            keys,
            {k: detail[k][0] for k in keys},
            {k: detail[k][1] for k in keys},  # type: ignore[misc]
            (S, Z),
            sign,
        )
        return ParsedDPOMDP(
            source=self.source,
            agent_names=agent_names,
            discount=discount,
            values=values,
            state_names=self.states,
            action_names=self.action_names,
            observation_names=self.obs_names,
            n_actions=self.n_actions,
            n_observations=self.n_obs,
            T=T if isinstance(T, np.ndarray) else None,
            T_sparse=None if isinstance(T, np.ndarray) else T,
            O=self.O,
            R=R,
            b0=b0,
            reward_outcome=outcome,
            warnings=tuple(self.warnings),
            T_lines=self.T_lines,
            O_lines=self.O_lines,
            start_line=start_line,
            discount_line=discount_line,
            last_line=self.last_line,
        )
