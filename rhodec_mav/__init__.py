"""rhodec-mav: optimal ρDec-POMDP planning for MAV teams with periodic communication.

The public API, imported lazily (``import rhodec_mav`` loads nothing but this module; each
name is imported from its module on first use)::

    from rhodec_mav import RhoDecPOMDP, MAAStar, solve, load_mission
    sol = solve(MAAStar(), load_mission("two_mav_tracking").model, horizon=3)

Model (:mod:`rhodec_mav.model`): ``RhoDecPOMDP``, ``Objective``, ``ModelError``,
``shannon_entropy``, ``one_minus_max``, ``one_minus_sum_squares``, ``custom_uncertainty``.
Planners (:mod:`rhodec_mav.planners`): ``solve``, ``MAAStar``, ``BruteForce``, ``Solution``,
``PlannerError``. Policies (:mod:`rhodec_mav.policy`): ``JointPolicy``, ``LocalPolicy``,
``evaluate``, ``simulate``, ``PolicyError``. Missions (:mod:`rhodec_mav.mission`):
``load_mission``, ``Mission``, ``MissionError``. Domains: ``mav_tracking_model``,
``benchmark_model``, ``read_dpomdp``, ``write_dpomdp``. ``__version__`` is the installed
distribution's version (pyproject's ``version`` in a checkout that is not installed).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: public name → module that defines it
_EXPORTS: dict[str, str] = {
    "RhoDecPOMDP": "rhodec_mav.model",
    "Objective": "rhodec_mav.model",
    "ModelError": "rhodec_mav.model",
    "shannon_entropy": "rhodec_mav.model",
    "one_minus_max": "rhodec_mav.model",
    "one_minus_sum_squares": "rhodec_mav.model",
    "custom_uncertainty": "rhodec_mav.model",
    "solve": "rhodec_mav.planners",
    "MAAStar": "rhodec_mav.planners",
    "BruteForce": "rhodec_mav.planners",
    "Solution": "rhodec_mav.planners",
    "PlannerError": "rhodec_mav.planners",
    "JointPolicy": "rhodec_mav.policy",
    "LocalPolicy": "rhodec_mav.policy",
    "PolicyError": "rhodec_mav.policy",
    "evaluate": "rhodec_mav.policy",
    "simulate": "rhodec_mav.policy",
    "load_mission": "rhodec_mav.mission",
    "Mission": "rhodec_mav.mission",
    "MissionError": "rhodec_mav.mission",
    "mav_tracking_model": "rhodec_mav.domains.mav_tracking",
    "benchmark_model": "rhodec_mav.domains.benchmarks",
    "read_dpomdp": "rhodec_mav.domains.dpomdp",
    "write_dpomdp": "rhodec_mav.domains.dpomdp",
}

__all__ = [
    "__version__",
    "BruteForce",
    "JointPolicy",
    "LocalPolicy",
    "MAAStar",
    "Mission",
    "MissionError",
    "ModelError",
    "Objective",
    "PlannerError",
    "PolicyError",
    "RhoDecPOMDP",
    "Solution",
    "benchmark_model",
    "custom_uncertainty",
    "evaluate",
    "load_mission",
    "mav_tracking_model",
    "one_minus_max",
    "one_minus_sum_squares",
    "read_dpomdp",
    "shannon_entropy",
    "simulate",
    "solve",
    "write_dpomdp",
]


def _version() -> str:
    """The installed distribution's version, else pyproject.toml's beside the package."""
    from importlib import metadata

    try:
        return metadata.version("rhodec-mav")
    except metadata.PackageNotFoundError:
        import tomllib
        from pathlib import Path

        pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
        try:
            return str(tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["version"])
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            return "0+unknown"


def __getattr__(name: str) -> Any:
    if name == "__version__":  # on first use: importlib.metadata costs ~30 ms of start-up
        globals()["__version__"] = version = _version()
        return version
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'rhodec_mav' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:  # for type checkers and IDEs; at run time the names load on first use
    __version__: str
    from rhodec_mav.domains.benchmarks import benchmark_model
    from rhodec_mav.domains.dpomdp import read_dpomdp, write_dpomdp
    from rhodec_mav.domains.mav_tracking import mav_tracking_model
    from rhodec_mav.mission import Mission, MissionError, load_mission
    from rhodec_mav.model import (
        ModelError,
        Objective,
        RhoDecPOMDP,
        custom_uncertainty,
        one_minus_max,
        one_minus_sum_squares,
        shannon_entropy,
    )
    from rhodec_mav.planners import BruteForce, MAAStar, PlannerError, Solution, solve
    from rhodec_mav.policy import JointPolicy, LocalPolicy, PolicyError, evaluate, simulate
