"""The mission files shipped with the package (package data), found by name.

``two_mav_tracking`` is the paper's mission, ``sector_tracking`` the sector-tracking one of
Section VI. In a source checkout the top-level ``missions/`` folder is a symbolic link to this
directory, so ``missions/two_mav_tracking.toml`` and the name ``two_mav_tracking`` are the
same file in a checkout, an editable install and a wheel.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DEFAULT_MISSION", "MISSIONS_DIR", "mission_names", "packaged_mission"]

#: The directory holding the packaged ``*.toml`` missions.
MISSIONS_DIR = Path(__file__).resolve().parent


def mission_names() -> tuple[str, ...]:
    """Names of the packaged missions (file stems), sorted."""
    return tuple(sorted(p.stem for p in MISSIONS_DIR.glob("*.toml")))


def packaged_mission(name: str) -> Path | None:
    """The packaged mission file called ``name`` (with or without ``.toml``), else None."""
    stem = name[: -len(".toml")] if name.endswith(".toml") else name
    path = MISSIONS_DIR / f"{stem}.toml"
    return path if stem and "/" not in stem and path.is_file() else None


#: The paper's mission, the default of ``demo`` and the experiments.
DEFAULT_MISSION = MISSIONS_DIR / "two_mav_tracking.toml"
