"""The zenoh key expressions of one mission (:class:`Keys`, the table in :mod:`.messages`);
re-exported by :mod:`.messages`."""

from __future__ import annotations

from dataclasses import dataclass

from rhodec_mav.runtime.rejects import PacketError


def _check_mission_name(mission: str) -> str:
    if not mission or any(ch in mission for ch in "/*$?#") or mission != mission.strip():
        raise ValueError(
            f"mission name {mission!r} cannot be used in a zenoh key (no '/', '*', '$', '?', '#')"
        )
    return mission


@dataclass(frozen=True)
class Keys:
    """The key expressions of one mission."""

    mission: str

    def __post_init__(self) -> None:
        _check_mission_name(self.mission)

    @property
    def root(self) -> str:
        return f"rhodec/{self.mission}"

    def history(self, agent: int | str) -> str:
        return f"{self.root}/agent/{agent}/history"

    def status(self, agent: int | str) -> str:
        return f"{self.root}/agent/{agent}/status"

    def policy(self, agent: int | str) -> str:
        return f"{self.root}/agent/{agent}/policy"

    def alive(self, agent: int | str) -> str:
        return f"{self.root}/alive/{agent}"

    @property
    def all_histories(self) -> str:
        return self.history("*")

    @property
    def all_statuses(self) -> str:
        return self.status("*")

    @property
    def all_policies(self) -> str:
        return self.policy("*")

    @property
    def all_alive(self) -> str:
        return self.alive("*")

    @property
    def gcs_status(self) -> str:
        return f"{self.root}/gcs/status"

    @property
    def gcs_alive(self) -> str:
        return self.alive("gcs")

    def agent_of(self, key: str, kind: str) -> int:
        """The agent id in ``rhodec/<m>/agent/<i>/<kind>`` or ``rhodec/<m>/alive/<i>``.

        Raises :class:`PacketError` (``key_mismatch``) for any other key."""
        parts = str(key).split("/")
        if kind == "alive":
            ok = len(parts) == 4 and parts[:3] == ["rhodec", self.mission, "alive"]
            idx = 3
        else:
            ok = (len(parts) == 5 and parts[:3] == ["rhodec", self.mission, "agent"]
                  and parts[4] == kind)
            idx = 3
        if not ok or not parts[idx].isdigit():
            raise PacketError("key_mismatch", f"key {key!r} is not a {kind} key of mission "
                              f"{self.mission!r}")
        return int(parts[idx])
