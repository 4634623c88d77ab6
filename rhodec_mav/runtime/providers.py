"""The model provider of a mission's ``domain.kind`` (:mod:`.model_provider`): the sector-tracking
mission's KF re-mapped per planning step (:class:`.sector_planning.SectorModelProvider`), the
fixed model for every other mission (:class:`.model_provider.FixedModel`)."""

from __future__ import annotations

from rhodec_mav.runtime.model_provider import FixedModel, ModelProvider
from rhodec_mav.runtime.settings import RuntimeSettings


def make_provider(settings: RuntimeSettings) -> ModelProvider:
    """The provider of the mission's ``domain.kind``."""
    if settings.mission.domain_kind == "sector_tracking":
        from rhodec_mav.runtime.sector_planning import SectorModelProvider

        return SectorModelProvider(settings)
    return FixedModel(settings.model)
