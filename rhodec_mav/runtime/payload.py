"""Payload control: the one interface the agent uses to switch camera / radar and read detections.

One step of the agent is ``controller.trigger(action) -> observation``. Over MAVLink
(docs/mavlink.md has the full mapping) a step is:

1. Radar power: ``MAV_CMD_DO_SET_RELAY`` (param1 = relay 0, param2 = 1 on / 0 off) to the
   autopilot (component 1), sent whenever the required state differs from the last
   acknowledged one (radar step → on, camera step → off). The vehicle reports RELAY_STATUS.
2. Measurement: camera step → ``MAV_CMD_IMAGE_START_CAPTURE`` to the camera (component 100),
   param3 = 1 image, param4 = capture sequence number (we use step + 1); radar step →
   ``MAV_CMD_RADAR_MEASURE`` (= ``MAV_CMD_USER_1``, 31010) to the autopilot, param1 =
   sequence number (step + 1). The vehicle books a new measurement for the world's current
   step ("now"); a repeated sequence number is the same measurement again (idempotent).
3. Detection: the measuring component sends ``DEBUG_VECT`` named ``RDEC_DET`` with
   ``time_usec`` = the step it was booked for, ``x`` = perceived location index (−1: none,
   the step was missed), ``y`` = action (0 camera, 1 radar), ``z`` = 0. A camera also sends
   CAMERA_IMAGE_CAPTURED. When the detection does not arrive in time it is re-requested with
   ``MAV_CMD_REQUEST_MESSAGE`` (param1 = 250 DEBUG_VECT, param2 = step) to the measuring
   component.

Commands follow the MAVLink command protocol: retransmission with ``confirmation`` counting
up, ACK results handled (ACCEPTED ok; IN_PROGRESS waits for the final ACK; DENIED,
UNSUPPORTED, FAILED, TEMPORARILY_REJECTED raise :class:`CommandRejected`), and
:class:`CommandTimeout` naming command, target, attempts and time waited.
"""

from __future__ import annotations

import abc
import enum
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from rhodec_mav.runtime.messages import SensorReport
from rhodec_mav.runtime.protocol import (
    CAMERA,
    DETECTION_NAME,
    MAV_RESULT_NAMES,
    NO_OBSERVATION,
    RADAR,
    command_name,
)


class PayloadError(RuntimeError):
    """Base of every payload-control error."""


class CommandTimeout(PayloadError):
    """No final COMMAND_ACK arrived after every attempt."""

    def __init__(
        self, command: int, target_system: int, target_component: int, attempts: int, waited: float
    ) -> None:
        self.command = command
        self.target_system = target_system
        self.target_component = target_component
        self.attempts = attempts
        self.waited = waited
        super().__init__(
            f"{command_name(command)} to system {target_system} component {target_component}: "
            f"no final COMMAND_ACK after {attempts} attempt(s), waited {waited:.3f} s"
        )


class CommandRejected(PayloadError):
    """The vehicle answered a command with a result other than ACCEPTED."""

    def __init__(
        self, command: int, target_system: int, target_component: int, result: int, attempts: int
    ) -> None:
        self.command = command
        self.target_system = target_system
        self.target_component = target_component
        self.result = result
        self.attempts = attempts
        super().__init__(
            f"{command_name(command)} to system {target_system} component {target_component}: "
            f"{MAV_RESULT_NAMES.get(result, str(result))} (attempt {attempts})"
        )


class DetectionTimeout(PayloadError):
    """The measurement was acknowledged but no detection report arrived in time."""

    def __init__(self, system: int, step: int, action: int, requests: int, waited: float) -> None:
        self.system = system
        self.step = step
        self.action = action
        self.requests = requests
        self.waited = waited
        super().__init__(
            f"system {system} step {step} ({'radar' if action == RADAR else 'camera'}): no "
            f"{DETECTION_NAME} detection after {requests} measurement request(s), "
            f"waited {waited:.3f} s"
        )


class StepMissed(PayloadError):
    """The world resolved the step without this MAV (it was late): no observation of it.

    ``booked``: the later step the vehicle booked the measurement for instead (None: the step
    itself, the world resolved it without this MAV's measurement), with the ``observation``
    of that booked step (None: none delivered) and the ``action`` the world counted there —
    so a late agent keeps the observation it did get."""

    def __init__(self, system: int, step: int, booked: int | None = None,
                 observation: int | None = None, action: int | None = None) -> None:
        self.system = system
        self.step = step
        self.booked = booked
        self.observation = observation
        self.action = action
        extra = ""
        if booked is not None and booked != step:
            extra = (f"; the measurement was booked for step {booked}"
                     + (f" (observation {observation})" if observation is not None else ""))
        super().__init__(f"system {system} missed step {step}: the world counted it as camera "
                         f"without an observation{extra}")


class ConnectionTimeout(PayloadError):
    """No HEARTBEAT from the vehicle's autopilot within the connect timeout."""


@dataclass(frozen=True)
class Detection:
    """One detection report: ``observation`` is the perceived location index."""

    system: int
    component: int
    step: int
    observation: int
    action: int


class LinkEvent(enum.StrEnum):
    LOST = "lost"
    REGAINED = "regained"


@dataclass
class CommandStats:
    """Counters of one controller (for tests and the benchmark); ``round_trips``: the
    seconds of the last :data:`ROUND_TRIPS_KEPT` command round trips (bounded memory)."""

    commands: int = 0
    attempts: int = 0
    retries: int = 0
    detection_requests: int = 0
    round_trips: deque[float] = field(default_factory=lambda: deque(maxlen=ROUND_TRIPS_KEPT))


#: Command round trips a controller's statistics keep.
ROUND_TRIPS_KEPT = 1024


LinkListener = Callable[[LinkEvent, int], None]


class PayloadController(abc.ABC):
    """Camera / radar payload control of one MAV (MAVLink system ``system_id``).

    ``trigger(action)`` runs one step and returns the observation; steps count up from
    ``start_step`` (or pass ``step=`` explicitly). Subclasses implement the transport.
    ``command_timeout`` is the wait for one ACK attempt, ``command_attempts`` the number of
    transmissions of one command; ``trigger_timeout`` bounds a whole step.

    Every time of a payload (deadlines, waits, the link's silence, round trips) is read from
    :attr:`clock`: ``time.monotonic`` unless the agent flying it lends its deadline clock
    (:class:`.stall_clock.StallClock`), so a stall of the agent's process is no lost detection
    and no silent vehicle. The two agree until the first stall: set it before the first step.
    """

    #: Seconds to wait for a detection before asking for it again (backends set their own).
    detection_retry: float = 0.1

    def __init__(
        self,
        system_id: int,
        *,
        start_step: int = 0,
        command_timeout: float = 0.05,
        command_attempts: int = 20,
        trigger_timeout: float = 5.0,
        heartbeat_timeout: float = 3.0,
    ) -> None:
        if command_attempts < 1:
            raise ValueError("command_attempts must be ≥ 1")
        self.system_id = int(system_id)
        self.next_step = int(start_step)
        self.command_timeout = float(command_timeout)
        self.command_attempts = int(command_attempts)
        self.trigger_timeout = float(trigger_timeout)
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.stats = CommandStats()
        self.clock: Callable[[], float] = time.monotonic  # seconds (class docstring)
        self._radar_on: bool | None = None
        self._link_listeners: list[LinkListener] = []
        self._link_lock = threading.Lock()
        self.link_up = False
        # detections by step, filled by the backend's receiving thread under ``_cond``
        self._cond = threading.Condition()
        self._detections: dict[int, Detection] = {}

    def _take_detection(self, step: int) -> Detection | None:
        """The detection of ``step`` — or of the earliest later step (this MAV was late) — if it
        has arrived (caller holds ``_cond``). Copies of earlier steps' detections (answers to
        retransmissions that came after the first) are dropped: memory stays bounded."""
        for old in [k for k in self._detections if k < step]:
            del self._detections[old]
        if step in self._detections:
            return self._detections.pop(step)
        later = [k for k in self._detections if k > step]
        return self._detections.pop(min(later)) if later else None

    def _wait_detection(self, step: int, until: float) -> Detection | None:
        """The detection of ``step`` — or of a later step (this MAV was late) — by ``until``."""
        with self._cond:
            while True:
                det = self._take_detection(step)
                if det is not None:
                    return det
                left = until - self.clock()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def _detect(self, step: int, action: int, deadline: float, send: Callable[[], None],
                resend: Callable[[], None]) -> Detection:
        """``send()`` the measurement command of ``step``, then wait for its detection; each
        ``detection_retry`` seconds without one (lost, or the step still open) ``resend()`` a
        request for it, until ``deadline`` (:attr:`clock`) → :class:`DetectionTimeout`."""
        start = self.clock()
        requests = 1
        self.stats.detection_requests += 1
        send()
        while True:
            det = self._wait_detection(step, min(deadline, self.clock() + self.detection_retry))
            if det is not None:
                return det
            if self.clock() >= deadline:
                raise DetectionTimeout(self.system_id, step, action, requests,
                                       self.clock() - start)
            requests += 1
            self.stats.detection_requests += 1
            resend()

    # ---- the interface -------------------------------------------------------------------
    @abc.abstractmethod
    def connect(self, timeout: float = 5.0) -> None:
        """Wait until the autopilot's HEARTBEAT is seen (raises :class:`ConnectionTimeout`)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop threads and close sockets (idempotent)."""

    @abc.abstractmethod
    def set_radar(self, on: bool, deadline: float | None = None) -> None:
        """Switch the radar relay; returns once the vehicle has ACKed it (retransmitting up to
        ``deadline``, :attr:`clock` seconds, when the backend retries to a deadline)."""

    @abc.abstractmethod
    def measure(self, action: int, step: int, deadline: float) -> Detection:
        """Send the measurement command of ``action`` for ``step`` and wait for the detection
        until ``deadline`` (:attr:`clock` seconds)."""

    def trigger(self, action: int, *, step: int | None = None, timeout: float | None = None) -> int:
        """One step: radar relay as ``action`` needs, measurement, observation.

        Returns the perceived location index. Raises :class:`StepMissed` if the world counted
        this MAV absent, :class:`CommandTimeout` / :class:`CommandRejected` /
        :class:`DetectionTimeout` otherwise.
        """
        if action not in (CAMERA, RADAR):
            raise ValueError(f"action must be 0 (camera) or 1 (radar), got {action!r}")
        k = self.next_step if step is None else int(step)
        self.next_step = k + 1
        deadline = self.clock() + (self.trigger_timeout if timeout is None else timeout)
        want = action == RADAR
        if self._radar_on is not want:
            self.set_radar(want, deadline)
            self._radar_on = want
        det = self.measure(action, k, deadline)
        if det.step != k:
            # The world resolved step k without us; our measurement was booked for det.step.
            self.next_step = det.step + 1
            z = None if det.observation == NO_OBSERVATION else det.observation
            raise StepMissed(self.system_id, k, det.step, z, det.action)
        if det.observation == NO_OBSERVATION:
            raise StepMissed(self.system_id, k)
        return det.observation

    # ---- per-epoch action parameters and sensor reports (the sector mission) ---------------
    def set_action_parameters(self, gimbal_yaw_deg: tuple[float, ...] | None) -> None:
        """What each action index means in the policy in force: the gimbal yaw (deg) of each
        sector (PolicyPacket.gimbal_yaw_deg). Camera/radar payloads have none: ignored."""
        return None

    def sensor_report(self, step: int) -> SensorReport | None:
        """The sensor report of ``step`` for the history packet (yaw and detection point);
        ``None`` for payloads without one (camera/radar)."""
        return None

    # ---- link supervision ------------------------------------------------------------------
    def on_link_event(self, listener: LinkListener) -> None:
        """Call ``listener(event, system_id)`` on link lost / regained."""
        with self._link_lock:
            self._link_listeners.append(listener)

    def _set_link(self, up: bool) -> None:
        with self._link_lock:
            if up == self.link_up:
                return
            self.link_up = up
            listeners = list(self._link_listeners)
        event = LinkEvent.REGAINED if up else LinkEvent.LOST
        for listener in listeners:
            listener(event, self.system_id)

    def __enter__(self) -> PayloadController:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
