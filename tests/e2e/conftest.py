"""The e2e tests' children: one :class:`Processes` per test, every process it started stopped
by its PID when the test ends (pass or fail)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from rhodec_mav.runtime.processes import Processes


@pytest.fixture
def procs() -> Iterator[Processes]:
    p = Processes()
    yield p
    p.stop_all()
