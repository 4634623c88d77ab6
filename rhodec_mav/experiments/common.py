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
        """(mission, model): the mission's model, transformed, with ``objective`` if given.

        A packaged mission is found in this process's installation even when the path was
        resolved in another one (a Dask worker on another machine, where the package lives
        elsewhere): :meth:`mission_file`."""
        from rhodec_mav.mission import load_mission

        mission = load_mission(self.mission_file())
        model: RhoDecPOMDP = mission.model
        if self.transform is not None:
            model = self.transform(model)
        if self.objective is not None:
            model = model.replace(objective=Objective.parse(self.objective))
        return mission, model

    def mission_file(self) -> Path:
        """``mission_path``; if that file does not exist here but is a packaged mission of
        another installation (``…/rhodec_mav/missions/NAME.toml``), this installation's
        packaged mission of that name."""
        from rhodec_mav.missions import packaged_mission

        p = Path(self.mission_path)
        if not p.exists() and p.parent.name == "missions" and p.parent.parent.name == "rhodec_mav":
            found = packaged_mission(p.name)
            if found is not None:
                return found
        return p
