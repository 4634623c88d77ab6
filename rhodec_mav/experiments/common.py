"""Loading a mission for an experiment, in the main process and in every worker.

Models hold closures (the uncertainty function) and are not pickled: each worker rebuilds the
model from the same (mission file, objective override), which gives the same tensors.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rhodec_mav.model import Objective, RhoDecPOMDP


def resolve_mission_path(path: str | Path | None) -> Path:
    """``path`` (a file, or a packaged mission's name) if given; else the packaged paper's
    mission ``two_mav_tracking``."""
    from rhodec_mav.mission import resolve_mission
    from rhodec_mav.missions import DEFAULT_MISSION

    return DEFAULT_MISSION if path is None else resolve_mission(path)


@dataclass(frozen=True)
class ExperimentSource:
    """Where an experiment's model comes from: a mission file, an optional objective and an
    optional ``transform`` (a module-level function model → model, for model variants that a
    mission file cannot express; it must be picklable to reach the workers)."""

    mission_path: str
    objective: str | None = None
    transform: Callable[[RhoDecPOMDP], RhoDecPOMDP] | None = None

    def load(self) -> tuple[Any, RhoDecPOMDP]:
        """(mission, model): the mission's model, transformed, with ``objective`` if given."""
        from rhodec_mav.mission import load_mission

        mission = load_mission(self.mission_path)
        model: RhoDecPOMDP = mission.model
        if self.transform is not None:
            model = self.transform(model)
        if self.objective is not None:
            model = model.replace(objective=Objective.parse(self.objective))
        return mission, model
