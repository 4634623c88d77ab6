"""Start-up of a command: the cyclic garbage collector paused while it imports and loads.

A command's start-up allocates a few hundred thousand objects that all live on (modules,
classes, functions, numpy's tables), and each collection they trigger traverses them again:
``gc.get_stats()`` after ``main(["solve", "dectiger", "--horizon", "2"])`` in a fresh process
counts 51 + 4 collections (generations 0 + 1) without these pauses, 21 + 1 with them; the CPU
they cost is in ``benchmarks/startup.py``'s rows (issue #18).
:func:`gc_paused` disables the collector for a block and enables it again after (if it was
enabled before); reference counting frees everything that is not in a cycle meanwhile, and
the cycles made in the block are collected by the first collection after it.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """The block runs with the cyclic garbage collector disabled (nested blocks: the outer
    one enables it again)."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
