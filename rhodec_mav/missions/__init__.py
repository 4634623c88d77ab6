"""The mission files shipped with the package (package data), found by name.

``two_mav_tracking`` is the paper's mission, ``sector_tracking`` the sector-tracking one of
Section VI. In a source checkout the top-level ``missions/`` folder is a symbolic link to this
directory, so ``missions/two_mav_tracking.toml`` and the name ``two_mav_tracking`` are the
same file in a checkout, an editable install and a wheel.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "DEFAULT_MISSION", "MISSIONS_DIR", "mission_names", "packaged_mission", "resolve_mission",
]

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


def resolve_mission(path: str | Path) -> Path:
    """The mission file that ``path`` names: the path itself when it exists; else the
    packaged mission when ``path`` is a bare name (``two_mav_tracking`` or
    ``two_mav_tracking.toml``) or ``missions/NAME.toml`` (the checkout's spelling, also valid
    after a wheel install); else ``path`` unchanged (re-exported by :mod:`rhodec_mav.mission`)."""
    p = Path(path)
    if p.exists():
        return p
    parts = p.parts
    if len(parts) == 1 or (len(parts) == 2 and parts[0] == "missions"):
        found = packaged_mission(parts[-1])
        if found is not None:
            return found
    return p


#: The paper's mission, the default of ``demo`` and the experiments.
DEFAULT_MISSION = MISSIONS_DIR / "two_mav_tracking.toml"
