"""A whole SITL mission: one :class:`World` and N :class:`MockVehicle` s on loopback UDP."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.runtime.stall_clock import StallClock
from rhodec_mav.runtime.world_check import world_hash as model_world_hash
from sitl_mock.faults import MavFaults
from sitl_mock.vehicle import Address, MockVehicle
from sitl_mock.world import RECORD_WINDOW, World


class SitlMission:
    """Start N simulated MAVs sharing one world; use as a context manager.

    ``ports[i]`` is the UDP port of MAV i + 1 (0 / missing = ephemeral); ``peers[i]`` the
    addresses MAV i + 1 sends to unasked; ``faults`` maps MAVLink system id → :class:`MavFaults`.
    Other keywords go to :class:`World` (``step_timeout``, ``n_steps``, ``b0``,
    ``ground_truth``, ``record_window``: the steps kept in memory by the world and by each
    vehicle) and :class:`MockVehicle` (``signing_key``, ``heartbeat_interval``,
    ``telemetry_interval``). ``world`` / ``vehicle_class``: another world and vehicle kind
    (the sector-tracking mission's :mod:`sitl_mock.sector`); then ``model`` only gives the
    number of MAVs and the world keywords are not used. ``world_hash``: the world-model hash
    the vehicles publish (parameters RDEC_MHASH0..3, :mod:`rhodec_mav.runtime.world_check`);
    default the hash of ``model`` for the camera/radar world, none for another ``world``
    unless given. ``world_clock``: the clock of the given ``world``'s step deadline, started
    and stopped with the mission (default: one of its own for the world it makes).
    """

    def __init__(
        self,
        model: RhoDecPOMDP,
        seed: int = 0,
        *,
        ports: Sequence[int] | None = None,
        peers: Mapping[int, Sequence[Address]] | None = None,
        faults: Mapping[int, MavFaults] | None = None,
        fault_seed: int | None = None,
        signing_key: bytes | None = None,
        step_timeout: float | None = 2.0,
        n_steps: int | None = None,
        b0: np.ndarray | None = None,
        ground_truth: str | Path | None = None,
        record_window: int = RECORD_WINDOW,
        heartbeat_interval: float = 1.0,
        telemetry_interval: float = 0.25,
        host: str = "127.0.0.1",
        world: World | None = None,
        vehicle_class: type[MockVehicle] = MockVehicle,
        world_hash: str | None = None,
        world_clock: StallClock | None = None,
    ) -> None:
        # the step deadline skips this process's stalls: a stalled mock would otherwise count
        # MAVs absent whose commands wait unread in its sockets (rhodec_mav.runtime.stall_clock)
        self.world_clock = world_clock or StallClock(name="the SITL world")
        self.world = world if world is not None else World(
            model, model.n_agents, seed, step_timeout=step_timeout, n_steps=n_steps, b0=b0,
            ground_truth=ground_truth, record_window=record_window, clock=self.world_clock.now,
        )
        if world_hash is None and world is None:
            world_hash = model_world_hash(model)
        self.world_hash = world_hash
        self.world.world_hash = world_hash  # read by the vehicles' parameter tables
        self.vehicles: list[MockVehicle] = []
        try:
            for i in range(model.n_agents):
                sysid = i + 1
                port = ports[i] if ports is not None and i < len(ports) else 0
                self.vehicles.append(
                    vehicle_class(
                        self.world, i, host=host, port=port,
                        peers=(peers or {}).get(sysid, ()),
                        faults=(faults or {}).get(sysid),
                        fault_seed=seed if fault_seed is None else fault_seed,
                        signing_key=signing_key,
                        heartbeat_interval=heartbeat_interval,
                        telemetry_interval=telemetry_interval,
                    )
                )
        except BaseException:
            self.stop()
            raise

    @property
    def addresses(self) -> list[Address]:
        """(host, port) of each MAV, index i = system i + 1."""
        return [v.address for v in self.vehicles]

    def vehicle(self, system_id: int) -> MockVehicle:
        return self.vehicles[system_id - 1]

    def start(self) -> SitlMission:
        self.world_clock.start()
        for v in self.vehicles:
            v.start()
        return self

    def stop(self) -> None:
        """Stop every vehicle and close the ground-truth file (idempotent)."""
        for v in self.vehicles:
            v.stop()
        self.world.close()
        self.world_clock.stop()

    def __enter__(self) -> SitlMission:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
