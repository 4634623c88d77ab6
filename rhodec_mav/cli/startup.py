"""Start-up of a command: the cyclic garbage collector paused while it imports and loads.

A command's start-up allocates a few hundred thousand objects that all live on (modules,
classes, functions, numpy's tables): each of the ~50 collections they trigger traverses the
young ones, and the older generations' the lot — 10–15 ms of CPU per ``rhodec-gcs solve`` of a
small benchmark measured here, a fifth of what it costs above ``import numpy`` (issue #18).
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
