"""The sector-tracking mission on the running system (paper Sec. VI, issue #7; design.md §4).

**Gimbal ↔ sector mapping.** The mission frame is planar, x = East, y = North (metres);
sector directions θ are radians counter-clockwise from +x (domains/sector_tracking.py). A
sector is pointed with ``MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW`` (1000) with pitch 0 and an
absolute yaw (``GIMBAL_MANAGER_FLAGS_YAW_LOCK``), and MAVLink yaw is in degrees clockwise from
North, so

    ψ(θ) = wrap₁₈₀(90° − θ·180/π) ∈ [−180°, 180°),     θ(ψ) = wrap_π((90° − ψ)·π/180).

Epoch e's fan is anchored at the KF mean μ̂_e at step e·c (``fan_anchor = "plan"``): observer
k's action j (0-based) has θ_kj = ∠(μ̂_e − o_k) + (j − (n−1)/2)·w (:func:`sector_fan`), and
agent k's policy packet carries ψ(θ_k0) … ψ(θ_k,n−1) in its ``gimbal`` field.

**Ground station** (:class:`SectorModelProvider`, the ground station's model provider): a
filterpy KF (:func:`rhodec_mav.domains.sector_kf.make_kf`: state (x, y, vx, vy), constant
velocity, Δt, white acceleration σ_a, R = σ_fix² I). When period k (steps kc … kc+c−1) closes,
for each step t of it: predict; then for agent 1, 2, … in turn, if its history entry of t has
observation *detected* and its sensor report a point p: update with p if p lies in the sector
of the reported yaw (``Sector.contains``) and passes the χ² gate (:func:`gated`); then project
the mean onto the arena (:func:`project_to_box`) — the order and functions of
experiments/sectors.py's ``run_episode``. From the estimate Estimate(x̂, P) after step
(k+1)c − 1 it builds M_{k+1} = ``sector_tracking_model(params, estimate, anchor = μ̂)`` and
plans epoch k + 1 from M_{k+1}.b0 (re-mapped: a new grid centred at μ̂, covering ±3σ).

**Mission log / resume.** The ``period`` record of period k carries ``model_state``: the KF
mean x̂ (4) and covariance P (4×4) after the period, the anchor, the grid centre and cell size,
the fan yaws, the per-step KF means and entropies and which history packets (log seqs) were
fed. x̂ and P are written as JSON floats (exact round trip), so a restarted ground station
(:meth:`SectorModelProvider.restore`) continues with the bit-identical filter, and
``rhodec-gcs replay`` recomputes the filter from the logged packets and checks it.

**Monitor.** b_t over M_e's grid: M_e.b0 at t = e·c, then the exact step update on M_e.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict, deque
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from rhodec_mav.domains.sector_kf import gated, make_kf, position_entropy, project_to_box
from rhodec_mav.domains.sector_tracking import (
    DETECTED,
    Estimate,
    Sector,
    SectorModel,
    SectorTrackingParams,
    initial_estimate,
    overlap_area,
    sector_fan,
    sector_tracking_model,
    wrap_angle,
)
from rhodec_mav.mission import Mission, MissionError
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.runtime.model_provider import Histories, ModelProvider
from rhodec_mav.runtime.settings import RuntimeSettings

#: Version of the ``model_state`` record this module writes.
STATE_VERSION = 1
#: Sector models kept built (older epochs are rebuilt from their logged estimate on demand).
MODEL_CACHE = 4
#: Epochs whose estimate and record are kept (memory stays bounded on a long mission; the
#: monitor never lags this far behind planning, the log has them all).
STATE_WINDOW = 512


# ---- gimbal <-> sector ------------------------------------------------------------------------


def yaw_from_direction(theta: float) -> float:
    """ψ (deg, clockwise from North, in [−180, 180)) of the direction θ (rad, CCW from East)."""
    return float((90.0 - math.degrees(theta) + 180.0) % 360.0 - 180.0)


def direction_from_yaw(yaw_deg: float) -> float:
    """θ (rad, CCW from East, in [−π, π)) of the gimbal yaw ψ (deg, clockwise from North)."""
    return float(wrap_angle(math.radians(90.0 - float(yaw_deg))))


def fan_yaws(params: SectorTrackingParams, anchor: Sequence[float]) -> tuple[tuple[float, ...],
                                                                              ...]:
    """Y[k][j] = ψ(θ_kj): the gimbal yaw of each sector j of each observer k for the fan
    anchored at ``anchor``."""
    return tuple(tuple(yaw_from_direction(s.direction) for s in sector_fan(params, k, anchor))
                 for k in range(len(params.observers)))


def sector_for_yaw(params: SectorTrackingParams, observer: int, yaw_deg: float) -> Sector:
    """The sector observer ``observer`` (0-based) senses with its gimbal at yaw ψ."""
    o = params.observers[observer]
    return Sector((float(o[0]), float(o[1])), direction_from_yaw(yaw_deg), params.width,
                  float(params.ranges[observer]))


def sector_index(yaws: Sequence[float], yaw_deg: float, width_deg: float) -> int | None:
    """The action whose yaw is within half a sector width of ``yaw_deg`` (None: none is)."""
    best = min(range(len(yaws)), key=lambda j: abs((yaws[j] - yaw_deg + 180.0) % 360.0 - 180.0))
    off = abs((yaws[best] - yaw_deg + 180.0) % 360.0 - 180.0)
    return best if off <= 0.5 * width_deg else None


def mission_params(mission: Mission) -> SectorTrackingParams:
    """The sector parameters of a mission with the mission's horizon and objective (as
    experiments.sectors.params_from_mission); the running system needs ``fan_anchor = plan``."""
    params = SectorTrackingParams.from_mapping(mission.domain_params)
    if params.fan_anchor != "plan":
        raise MissionError(
            "domain.fan_anchor: the running system points the fan once per planning step "
            "(policy packet); 'step' is for the simulated experiment only — use 'plan'")
    if len(params.observers) != mission.model.n_agents:
        raise MissionError("domain.observers: one observer per agent is needed")
    return replace(params, horizon=mission.horizon, objective=mission.objective.value)


# ---- the ground station's model provider -------------------------------------------------------


class SectorModelProvider(ModelProvider):
    """KF at the ground station, finite model re-mapped per planning step (module docstring)."""

    def __init__(self, settings: RuntimeSettings) -> None:
        super().__init__(settings.model)
        self.params = mission_params(settings.mission)
        self.c = settings.c
        self.n = settings.model.n_agents
        self.kf = make_kf(self.params)
        est = initial_estimate(self.params)
        self._states: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {
            0: (est.mean.copy(), est.cov.copy(), est.position.copy())}
        self._models: OrderedDict[int, SectorModel] = OrderedDict()
        self._records: dict[int, dict[str, Any]] = {}
        self.build_seconds: deque[float] = deque(maxlen=4096)
        # running totals over every closed period (for the summary)
        self.totals = {"steps": 0, "entropy_sum": 0.0, "final_entropy": float("nan"),
                       "fixes": 0, "detections": 0, "overlap": 0}
        self._period_builds: deque[float] = deque(maxlen=4096)

    # ---- models ----------------------------------------------------------------------------
    def sector_model(self, epoch: int) -> SectorModel | None:
        """M_epoch with its grid and fans (built from the epoch's estimate, cached)."""
        sm = self._models.get(epoch)
        if sm is not None:
            self._models.move_to_end(epoch)
            return sm
        state = self._states.get(epoch)
        if state is None:
            return None
        mean, cov, anchor = state
        t0 = time.perf_counter()
        sm = sector_tracking_model(self.params, Estimate(mean.copy(), cov.copy()), anchor)
        self.build_seconds.append(time.perf_counter() - t0)
        self._models[epoch] = sm
        while len(self._models) > MODEL_CACHE:
            self._models.popitem(last=False)
        return sm

    def model(self, epoch: int) -> RhoDecPOMDP | None:
        sm = self.sector_model(epoch)
        return None if sm is None else sm.model

    def estimate(self, epoch: int) -> Estimate | None:
        """The KF estimate M_epoch was built from (at step epoch·c)."""
        state = self._states.get(epoch)
        return None if state is None else Estimate(state[0].copy(), state[1].copy())

    def anchor(self, epoch: int) -> np.ndarray | None:
        state = self._states.get(epoch)
        return None if state is None else state[2].copy()

    def step_prior(self, step: int, belief: np.ndarray) -> np.ndarray:
        if step % self.c == 0:
            sm = self.sector_model(step // self.c)
            if sm is not None:
                return np.array(sm.model.b0, dtype=float)
        return belief

    def policy_fields(self, epoch: int, agent: int) -> dict[str, Any]:
        anchor = self.anchor(epoch)
        if anchor is None:
            return {}
        return {"gimbal_yaw_deg": fan_yaws(self.params, anchor)[agent - 1]}

    # ---- the KF over one period ------------------------------------------------------------
    def next_epoch(self, period: int, belief: np.ndarray, histories: Histories
                   ) -> tuple[np.ndarray, dict[str, Any]]:
        """Feed period ``period``'s detections to the KF and build M_{period+1} (module
        docstring); returns (M_{period+1}.b0, the ``model_state`` record)."""
        kf, p = self.kf, self.params
        step_means: list[list[float]] = []
        step_entropy: list[float] = []
        fed: list[list[int]] = []
        yaws: list[list[float | None]] = []
        detections = 0
        for j in range(self.c):
            kf.predict()
            fed_t: list[int] = []
            yaw_t: list[float | None] = []
            for agent in range(1, self.n + 1):
                got = histories.get(agent)
                pkt = got[0] if got is not None else None
                e = pkt.entries[j] if pkt is not None else None
                rep = pkt.detections[j] if pkt is not None and pkt.detections else None
                yaw_t.append(None if rep is None else rep.yaw_deg)
                if e is None or rep is None or e.observation != DETECTED or rep.point is None:
                    continue
                detections += 1
                point = np.array(rep.point, dtype=float)
                sector = sector_for_yaw(p, agent - 1, rep.yaw_deg)
                if bool(sector.contains(point)) and gated(kf, point, p.gate):
                    kf.update(point.reshape(2, 1))
                    fed_t.append(agent)
            if p.project_to_box:
                project_to_box(kf, p.box)
            step_means.append([float(v) for v in kf.x[:2, 0]])
            step_entropy.append(position_entropy(kf.P))
            fed.append(fed_t)
            yaws.append(yaw_t)
        mean = np.array(kf.x[:, 0], dtype=float)
        cov = np.array(kf.P, dtype=float)
        epoch = period + 1
        self._keep(epoch, (mean, cov, mean[:2].copy()))
        sm = self.sector_model(epoch)
        assert sm is not None
        record = {
            "kind": "sector_kf", "version": STATE_VERSION, "epoch": epoch,
            "step": epoch * self.c, "mean": mean.tolist(), "cov": cov.tolist(),
            "anchor": mean[:2].tolist(), "grid_centre": _grid_centre(sm),
            "cell_size": list(sm.grid.cell_size),
            "yaw_deg": [list(y) for y in fan_yaws(p, mean[:2])],
            "step_means": step_means, "step_entropy_nats": step_entropy, "fed": fed,
            "reported_yaw_deg": yaws, "detections": detections,
            "packets": {str(a): int(seq) for a, (_, seq) in sorted(histories.items())},
            "build_seconds": self.build_seconds[-1] if self.build_seconds else None,
        }
        self._account(epoch, record)
        return np.array(sm.model.b0, dtype=float), record

    def _keep(self, epoch: int, state: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        self._states[epoch] = state
        for old in [e for e in self._states if e < epoch - STATE_WINDOW]:
            del self._states[old]
            self._records.pop(old, None)

    def _account(self, epoch: int, record: dict[str, Any]) -> None:
        """Keep the record and add its period to the running totals (once per period)."""
        self._records[epoch] = record
        t = self.totals
        ent = record["step_entropy_nats"]
        t["steps"] += len(ent)
        t["entropy_sum"] += float(sum(ent))
        if ent:
            t["final_entropy"] = float(ent[-1])
        t["fixes"] += sum(len(f) for f in record["fed"])
        t["detections"] += int(record["detections"])
        for yaw_t in record["reported_yaw_deg"]:
            if len(yaw_t) == 2 and all(y is not None for y in yaw_t):
                s1, s2 = (sector_for_yaw(self.params, k, float(y)) for k, y in enumerate(yaw_t))
                t["overlap"] += overlap_area(s1, s2) > 0.0
        if record.get("build_seconds") is not None:
            self._period_builds.append(float(record["build_seconds"]))

    def restore(self, epoch: int, record: dict[str, Any] | None) -> None:
        """Epoch ``epoch``'s estimate from its logged record; the KF continues from the
        latest one restored (the records come in log order)."""
        if record is None:
            raise MissionError(f"the mission log has no sector KF state for epoch {epoch}")
        if record.get("kind") != "sector_kf" or record.get("version") != STATE_VERSION:
            raise MissionError(f"the mission log's model state of epoch {epoch} is not a "
                               f"sector KF state of version {STATE_VERSION}")
        mean = np.asarray(record["mean"], dtype=float)
        cov = np.asarray(record["cov"], dtype=float)
        self._keep(epoch, (mean, cov, np.asarray(record["anchor"], dtype=float)))
        self._models.pop(epoch, None)
        self._account(epoch, record)
        if epoch >= max(self._states):
            self.kf.x = mean.reshape(4, 1).copy()
            self.kf.P = cov.copy()

    # ---- views -----------------------------------------------------------------------------
    def view(self, epoch: int) -> str | None:
        sm = self.sector_model(epoch)
        est = self.estimate(epoch)
        if sm is None or est is None:
            return None
        sx, sy = np.sqrt(np.diag(est.position_cov))
        dx, dy = sm.grid.cell_size
        rec = self._records.get(epoch)
        fed = ""
        if rec is not None:
            n_fed = sum(len(f) for f in rec["fed"])
            fed = f"; fed {n_fed} of {rec['detections']} detections of period {epoch - 1}"
        yaws = fan_yaws(self.params, est.position)
        fan = ", ".join(f"MAV{k + 1} a1..a{len(y)} {' '.join(f'{v:.1f}' for v in y)}°"
                        for k, y in enumerate(yaws))
        return (f"  KF at step {epoch * self.c}: mean ({est.position[0]:.3f}, "
                f"{est.position[1]:.3f}) m, σ ({sx:.3f}, {sy:.3f}) m, H "
                f"{position_entropy(est.cov):.2f} nats{fed}; grid centre "
                f"({_grid_centre(sm)[0]:.3f}, {_grid_centre(sm)[1]:.3f}), cells "
                f"{dx:.3f}×{dy:.3f} m; gimbal yaw {fan}")

    def summary(self) -> dict[str, Any]:
        t = self.totals
        n = int(t["steps"])
        builds = list(self._period_builds)
        out: dict[str, Any] = {
            "kind": "sector_tracking", "kf_steps": n,
            "mean_position_entropy_nats": t["entropy_sum"] / n if n else float("nan"),
            "final_position_entropy_nats": t["final_entropy"],
            "detections": int(t["detections"]), "fixes": int(t["fixes"]),
            "overlap_steps": int(t["overlap"]),
            "build_ms_median": 1000 * float(np.median(builds)) if builds else float("nan"),
        }
        out["lines"] = [
            f"  sector KF (steps 1..{n}): mean position entropy "
            f"{out['mean_position_entropy_nats']:.3f} nats, final "
            f"{out['final_position_entropy_nats']:.3f}; detections {out['detections']}, fed "
            f"{out['fixes']} (in sector and gated); steps with overlapping sectors "
            f"{out['overlap_steps']}; model build median {out['build_ms_median']:.1f} ms"]
        return out


def _grid_centre(sm: SectorModel) -> list[float]:
    g = sm.grid
    return [0.5 * float(g.x_edges[0] + g.x_edges[-1]), 0.5 * float(g.y_edges[0] + g.y_edges[-1])]
