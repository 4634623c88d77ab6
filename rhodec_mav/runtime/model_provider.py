"""The ground station's per-planning-step model hook (design.md §4, §5).

A :class:`ModelProvider` tells the ground station, for every epoch e (the policy that starts at
step e·c), which finite ρDec-POMDP M_e to plan with and which belief to plan from, and what
the monitor's belief over M_e's states is at a step. With c the communication period:

* :meth:`ModelProvider.model` (e) → M_e, or ``None`` while it is not known yet (the monitor
  waits for it);
* :meth:`ModelProvider.next_epoch` (k, b, histories) → the belief epoch k + 1 is planned from,
  called when period k closes with b = b_{(k+1)c} the exact joint belief over M_k's states
  (:func:`.joint_belief.period_belief`); it builds M_{k+1} and returns a JSON record of what is
  needed to rebuild it (the mission log keeps it in the ``period`` record as ``model_state``);
* :meth:`ModelProvider.restore` (k + 1, record) — the same state again from the log (resume,
  replay);
* :meth:`ModelProvider.step_prior` (t, b) → the monitor's b_t (b is the monitor's filtered
  belief: identity unless the model changes at step t);
* :meth:`ModelProvider.policy_fields` (e, agent) → extra fields of agent's policy packet.

:class:`FixedModel` is the MAV mission's provider: M_e = the mission's model for every e,
b_{(k+1)c} planned from as it is. The sector-tracking mission's provider (a Kalman filter
re-mapped to a 5×5 grid per planning step) is
:class:`rhodec_mav.runtime.sector_planning.SectorModelProvider`;
:func:`rhodec_mav.runtime.providers.make_provider` picks by the mission's ``domain.kind``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.runtime.messages import HistoryPacket

#: The histories of one closed period: agent id → (packet, log seq).
Histories = Mapping[int, tuple[HistoryPacket, int]]


class ModelProvider:
    """The fixed-model behaviour; subclasses override what changes per planning step."""

    def __init__(self, model: RhoDecPOMDP) -> None:
        self._model = model

    def model(self, epoch: int) -> RhoDecPOMDP | None:
        """M_epoch (``None``: not known yet)."""
        return self._model

    def next_epoch(self, period: int, belief: np.ndarray, histories: Histories
                   ) -> tuple[np.ndarray, dict[str, Any] | None]:
        """Period ``period`` closed with joint belief ``belief``: (planning belief of epoch
        period + 1, log record or ``None``)."""
        return belief, None

    def restore(self, epoch: int, record: dict[str, Any] | None) -> None:
        """Rebuild M_epoch from the record :meth:`next_epoch` returned for it."""

    def step_prior(self, step: int, belief: np.ndarray) -> np.ndarray:
        """The monitor's b_step given its filtered belief ``belief``."""
        return belief

    def policy_fields(self, epoch: int, agent: int) -> dict[str, Any]:
        """Keyword arguments added to agent ``agent``'s PolicyPacket of ``epoch``."""
        return {}

    def view(self, epoch: int) -> str | None:
        """A line for the live view when epoch ``epoch`` is published (None: nothing)."""
        return None

    def summary(self) -> dict[str, Any]:
        """Mission-specific summary entries (``lines``: printed under the summary)."""
        return {}


class FixedModel(ModelProvider):
    """M_e = the mission's model for every epoch (the MAV mission)."""
