"""The SITL mock of the sector-tracking mission (paper Sec. VI; docs/sector_tracking.md).

:class:`SectorWorld` is the lockstep :class:`~sitl_mock.world.World` with the simulated target
and sensors of :mod:`rhodec_mav.domains.sector_simulation` instead of a finite model: the target
trajectory and every sensor draw come from ``make_world(params, seed, steps)`` and each
observer's report from ``sense`` — the functions the in-process experiment uses, so the mock's
target and noise are the experiment's for the same seed. Step k resolves (all MAVs measured,
or the step deadline) as follows, with x_{k+1} = ``positions[k + 1]``:

* each MAV i that measured senses with the sector of the gimbal yaw ψ_i it was pointed at when
  it measured: S_i = ``sector_for_yaw(params, i, ψ_i)`` (apex o_i, direction θ(ψ_i) =
  90° − ψ_i, width w, range r_i);
* A_∩ = ``overlap_area(S_1, S_2)`` if both measured, else 0 (a MAV that did not measure
  emits nothing and cannot interfere); f_i = min(1, A_∩ / area(S_i));
* report_i = ``sense(params, S_i, x_{k+1}, f_i, draws[k + 1, i])``: corrupted with probability
  f_i (coin-flip detection at a point uniform in S_i), else a fix x_{k+1} + N(0, σ_fix² I) with
  probability 1 − p_fn if x_{k+1} ∈ S_i, or a false positive (probability p_fp) uniform in S_i;
* the observation z_i = 1 iff the report has a point **inside S_i** (the sensor reports
  what is in its field of view; the experiment's "only detections inside the chosen sector"),
  and the detection position is delivered with it.

:class:`SectorVehicle` is the :class:`~sitl_mock.vehicle.MockVehicle` with a gimbal: the
autopilot (component 1) is the gimbal manager and accepts ``MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW``
(COMMAND_ACK ACCEPTED; DENIED for a non-finite or out-of-range yaw or another gimbal device),
points the sensor (:meth:`SectorWorld.point`) and reports the attitude from the gimbal device
(component 154) in ``GIMBAL_DEVICE_ATTITUDE_STATUS`` (also at 1 Hz and on REQUEST_MESSAGE).
A camera capture books the measurement as in the MAV mission; the detection goes back as
``DEBUG_VECT`` ``RDEC_SEC`` (x, y = position, z = 1 / 0 / −1 no observation).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from rhodec_mav.domains.sector_simulation import make_world, sense
from rhodec_mav.domains.sector_tracking import (
    SectorTrackingParams,
    overlap_area,
    sector_tracking_model,
)
from rhodec_mav.runtime.protocol import (
    AUTOPILOT_COMPONENT,
    GIMBAL_COMPONENT,
    MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
    SECTOR_DETECTION_NAME,
)
from rhodec_mav.runtime.sector_planning import sector_for_yaw
from sitl_mock.vehicle import ACCEPTED, DENIED, MockVehicle, _Capture
from sitl_mock.world import StepRecord, World, WorldError

#: Yaw (deg) of a gimbal that has not been pointed yet (North).
NEUTRAL_YAW = 0.0


@dataclass(frozen=True)
class SectorStepRecord(StepRecord):
    """Ground truth of one step of the sector world. The :class:`StepRecord` fields keep their
    meaning where they have one (``acted``, ``observations`` = z_i, ``delivered``, ``reason``);
    the world sees gimbal yaws, not action indices, so ``state``, ``next_state``,
    ``actions`` and ``joint_action`` are −1. ``target`` = x_{k+1}; ``yaw_deg[i]`` = the yaw
    MAV i measured with (None: it did not measure); ``overlap`` = A_∩ (m²); ``fractions`` =
    f_i; ``corrupted`` / ``detected`` / ``points`` = the reports (a point is delivered only
    when z_i = 1); ``gimbal_commands[i]`` = pointing commands MAV i's vehicle has accepted
    (and ACKed) so far."""

    target: tuple[float, float] = (0.0, 0.0)
    yaw_deg: tuple[float | None, ...] = ()
    overlap: float = 0.0
    fractions: tuple[float, ...] = ()
    corrupted: tuple[bool, ...] = ()
    detected: tuple[bool, ...] = ()
    points: tuple[tuple[float, float] | None, ...] = ()
    gimbal_commands: tuple[int, ...] = ()

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["kind"] = "step"
        return d


class SectorWorld(World):
    """The sector-tracking world (module docstring). ``params`` as in the mission's
    ``[domain]``; other keywords go to :class:`World` (``step_timeout``, ``n_steps``,
    ``ground_truth``, ``clock``, …)."""

    def __init__(self, params: SectorTrackingParams, seed: int = 0, **kwargs: Any) -> None:  # noqa: ANN401
        self.params = params
        n = kwargs.get("n_steps")
        self.sim = make_world(params, seed, params.steps if n is None else int(n))
        self._pointing: dict[int, float] = {}
        self._act_yaw: dict[int, float] = {}
        self._accepted: dict[int, int] = {}
        model = sector_tracking_model(params).model
        super().__init__(model, model.n_agents, seed, **kwargs)

    def header(self) -> dict[str, Any]:
        h = super().header()
        h.update(domain="sector_tracking", target_start=list(self.sim.positions[0]),
                 observers=[list(o) for o in self.params.observers],
                 ranges=list(self.params.ranges), sector_width_deg=self.params.sector_width_deg)
        return h

    def point(self, mav: int, yaw_deg: float) -> None:
        """MAV ``mav``'s gimbal now points at yaw ψ (deg); its next measurement uses it."""
        with self._cond:
            self._pointing[mav] = float(yaw_deg)
            self._accepted[mav] = self._accepted.get(mav, 0) + 1

    def pointing(self, mav: int) -> float:
        with self._cond:
            return self._pointing.get(mav, NEUTRAL_YAW)

    def act(self, mav: int, action: int, step: int) -> Any:  # noqa: ANN401
        """As :meth:`World.act` (``action`` 0 = measure); the gimbal yaw at the first act of a
        step is the one the measurement uses."""
        with self._cond:  # an RLock: World.act takes it again
            if step == self._step and mav not in self._pending:
                self._act_yaw[mav] = self._pointing.get(mav, NEUTRAL_YAW)
            return super().act(mav, action, step)

    def _resolve_locked(self, reason: str) -> StepRecord:
        k = self._step
        if k + 1 >= len(self.sim.positions):
            raise WorldError(f"the sector world was made for {len(self.sim.positions) - 1} "
                             f"steps (step {k})")
        n, p = self.n_mavs, self.params
        acted = tuple(i in self._pending for i in range(n))
        yaws = tuple(self._act_yaw.get(i, NEUTRAL_YAW) if acted[i] else None for i in range(n))
        sectors = [None if y is None else sector_for_yaw(p, i, y) for i, y in enumerate(yaws)]
        inter = (overlap_area(sectors[0], sectors[1])
                 if n == 2 and sectors[0] is not None and sectors[1] is not None else 0.0)
        target = np.asarray(self.sim.positions[k + 1], dtype=float)
        obs, frac, corrupt, detected, points = [], [], [], [], []
        for i, sec in enumerate(sectors):
            if sec is None:
                obs.append(0)
                frac.append(0.0)
                corrupt.append(False)
                detected.append(False)
                points.append(None)
                continue
            f = min(1.0, inter / sec.area)
            rep = sense(p, sec, target, f, self.sim.draws[k + 1, i])
            obs.append(int(rep.fed))
            frac.append(float(f))
            corrupt.append(rep.corrupted)
            detected.append(rep.detected)
            points.append(None if rep.point is None else (float(rep.point[0]),
                                                         float(rep.point[1])))
        rec = SectorStepRecord(
            step=k, state=-1, actions=(-1,) * n, acted=acted, joint_action=-1, next_state=-1,
            observations=tuple(obs),
            delivered=tuple(z if a else None for z, a in zip(obs, acted, strict=True)),
            reason=reason, target=(float(target[0]), float(target[1])), yaw_deg=yaws,
            overlap=float(inter), fractions=tuple(frac), corrupted=tuple(corrupt),
            detected=tuple(detected), points=tuple(points),
            gimbal_commands=tuple(self._accepted.get(i, 0) for i in range(n)))
        self._act_yaw = {}
        return self._commit_locked(rec)


def yaw_quaternion(yaw_deg: float) -> list[float]:
    """(w, x, y, z) of a pure yaw ψ (pitch = roll = 0): (cos ψ/2, 0, 0, sin ψ/2)."""
    h = math.radians(yaw_deg) / 2.0
    return [math.cos(h), 0.0, 0.0, math.sin(h)]


class SectorVehicle(MockVehicle):
    """A :class:`MockVehicle` with a gimbal (module docstring); ``world`` a SectorWorld."""

    def __init__(self, world: SectorWorld, mav: int, **kwargs: Any) -> None:  # noqa: ANN401
        super().__init__(world, mav, **kwargs)
        self.sector_world = world
        enc = mavlink.MAVLink(None, self.system_id, GIMBAL_COMPONENT)
        ref = self._enc[AUTOPILOT_COMPONENT].signing
        if ref.secret_key is not None:
            enc.signing.secret_key = ref.secret_key
            enc.signing.sign_outgoing = True
            enc.signing.link_id = ref.link_id
            enc.signing.timestamp = ref.timestamp
        self._enc[GIMBAL_COMPONENT] = enc
        self.gimbal_acks = 0

    @property
    def gimbal_yaw(self) -> float:
        return self.sector_world.pointing(self.mav)

    def _send_heartbeats(self) -> None:
        super()._send_heartbeats()
        self._send(GIMBAL_COMPONENT, mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink.MAV_STATE_ACTIVE, 3))

    def _send_sys_status(self) -> None:  # the 1 Hz slot: also the gimbal attitude
        super()._send_sys_status()
        self._send_gimbal_status()

    def _send_gimbal_status(self, target: tuple[int, int] = (0, 0)) -> None:
        flags = (mavlink.GIMBAL_DEVICE_FLAGS_YAW_LOCK
                 | mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME)
        self._send(GIMBAL_COMPONENT, mavlink.MAVLink_gimbal_device_attitude_status_message(
            target[0], target[1], self._boot_ms(), flags, yaw_quaternion(self.gimbal_yaw),
            math.nan, math.nan, math.nan, 0, math.nan, math.nan, 0))

    def _autopilot_command(self, command: int, p: tuple[float, ...], src: tuple[int, int]) -> int:
        C = AUTOPILOT_COMPONENT
        if command == MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
            pitch, yaw, device = p[0], p[1], p[6]
            ok = (math.isfinite(yaw) and -180.0 <= yaw <= 180.0
                  and (math.isnan(pitch) or abs(pitch) <= 1e-6)
                  and (math.isnan(device) or int(device) in (0, GIMBAL_COMPONENT)))
            if not ok:
                self._ack(C, command, DENIED, src)
                return DENIED
            self.sector_world.point(self.mav, float(yaw))
            self.gimbal_acks += 1
            self._ack(C, command, ACCEPTED, src)
            self._send_gimbal_status(src)
            return ACCEPTED
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE and \
                int(p[0]) == mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS:
            self._ack(C, command, ACCEPTED, src)
            self._send_gimbal_status(src)
            return ACCEPTED
        return super()._autopilot_command(command, p, src)

    def _detection_message(
        self, step: int, cap: _Capture, rec: StepRecord, obs: int
    ) -> mavlink.MAVLink_message:
        """``RDEC_SEC``: x, y = the detection's position (0, 0 without one), z = observation."""
        pts = getattr(rec, "points", ())
        xy = pts[self.mav] if obs == 1 and self.mav < len(pts) and pts[self.mav] else (0.0, 0.0)
        return mavlink.MAVLink_debug_vect_message(
            SECTOR_DETECTION_NAME.encode(), step, float(xy[0]), float(xy[1]), float(obs))

