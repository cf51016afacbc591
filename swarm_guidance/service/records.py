"""Records of a flown run in the same form as a simulated one (trajectory.npz, criteria.json,
figures), so a kinematic run and a flown run of one scenario compare directly."""

from __future__ import annotations

import math

import numpy as np

from swarm_guidance.service.service import TickRecord
from swarm_guidance.simulate import Trajectory


def _backfill(x: np.ndarray) -> np.ndarray:
    """(K, n, ...) with the samples before a vehicle was first heard (NaN) set to its first
    known value; its ``active`` mask says those samples were not live."""
    x = x.copy()
    flat = x.reshape(x.shape[0], x.shape[1], -1)
    ok = np.isfinite(flat).all(axis=2)  # (K, n)
    for k in np.flatnonzero(~ok.all(axis=0)):
        good = np.flatnonzero(ok[:, k])
        if good.size:
            flat[: good[0], k] = flat[good[0], k]
    return x


class FlightRecorder:
    """Accumulates tick records; :meth:`trajectory` gives a :class:`Trajectory`.

    Stale vehicles are recorded at the service's dead-reckoned estimate with zero controls;
    the ``active`` mask (K, n) says which samples were live.
    """

    def __init__(self, informed_ids: frozenset[int], waypoints_m: np.ndarray, every: int = 1):
        self.informed_ids = informed_ids
        self.waypoints_m = waypoints_m
        self.every = max(1, every)
        self.rows: list[TickRecord] = []
        self._count = 0
        self.min_distance = math.inf
        self.max_abs = [0.0, 0.0, 0.0]

    def add(self, rec: TickRecord) -> None:
        act = np.flatnonzero(rec.active & np.isfinite(rec.state.R).all(axis=1))
        if act.size > 1:
            R = rec.state.R[act]
            d = R[:, None, :] - R[None, :, :]
            dist = np.sqrt(np.einsum("ijk,ijk->ij", d, d))
            np.fill_diagonal(dist, np.inf)
            self.min_distance = min(self.min_distance, float(dist.min()))
        for k, x in enumerate((rec.a, rec.r, rec.q)):
            if x.size:
                self.max_abs[k] = max(self.max_abs[k], float(np.max(np.abs(x))))
        if self._count % self.every == 0:
            self.rows.append(rec)
        self._count += 1

    def trajectory(self, waypoint_times: list[float]) -> Trajectory:
        if not self.rows:
            raise ValueError("nothing was recorded: no vehicle was ever fresh")
        rows = self.rows
        keep = self.heard_columns()
        st = lambda key: _backfill(np.stack([getattr(r.state, key) for r in rows])[:, keep])  # noqa: E731
        arr = lambda key: np.stack([getattr(r, key) for r in rows])[:, keep]  # noqa: E731
        t = np.array([r.t for r in rows])
        ids = [s for s, k in zip(rows[0].ids, keep, strict=True) if k]
        informed = np.array([s in self.informed_ids for s in ids])
        zeros = np.zeros(len(rows))
        traj = Trajectory(
            t=t - t[0], R=st("R"), T=st("T"), N=st("N"), B=st("B"), u=st("u"), a=arr("a"),
            r=arr("r"), q=arr("q"), terms_a=arr("terms_a"), terms_r=arr("terms_r"),
            terms_q=arr("terms_q"), waypoint_index=np.array([r.waypoint_index for r in rows]),
            lambda2=np.array([r.lambda2 for r in rows]), V=np.array([r.V for r in rows]),
            K_=zeros, J_H=zeros, J_F=zeros, J_T=zeros, informed=informed,
            waypoints_m=self.waypoints_m,
            waypoint_times=np.array([w - t[0] if math.isfinite(w) else math.nan
                                     for w in waypoint_times]),
            dt=float(np.median(np.diff(t))) if len(t) > 1 else 0.0,
            min_distance_step=self.min_distance, max_abs_a_step=self.max_abs[0],
            max_abs_r_step=self.max_abs[1], max_abs_q_step=self.max_abs[2],
        )  # fmt: skip
        return traj

    def heard_columns(self) -> np.ndarray:
        """(n,) bool: the vehicles heard at least once (the trajectory keeps only these)."""
        heard = np.zeros(len(self.rows[0].ids), dtype=bool)
        for r in self.rows:
            heard |= np.isfinite(r.state.R).all(axis=1)
        return heard

    def active(self) -> np.ndarray:
        return np.stack([r.active for r in self.rows])

    def control_states(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, n) each: every vehicle's authority state (authority.Control), why it is or is
        not commanded, and whether it was an obstacle to the others."""
        n = len(self.rows[0].ids)
        state = np.array([r.control or ["-"] * n for r in self.rows])
        why = np.array([r.why or [""] * n for r in self.rows])
        obstacle = np.stack([r.obstacle if r.obstacle is not None else np.zeros(n, dtype=bool)
                             for r in self.rows])  # fmt: skip
        return state, why, obstacle

    def input_rates(self) -> np.ndarray:
        """(K, n) position fixes per second arriving from each vehicle at each sample."""
        n = len(self.rows[0].ids)
        return np.stack([r.input_hz if r.input_hz is not None else np.zeros(n)
                         for r in self.rows])  # fmt: skip

    def commanded(self) -> np.ndarray:
        return np.stack([r.commanded for r in self.rows])

    def commands(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, n) each: the bank (rad) and airspeed (m/s) setpoints of the law at each sample
        (NaN for a vehicle not flying it; sent only where ``commanded``), and each vehicle's
        mode name ("-" before its first HEARTBEAT)."""
        bank = np.stack([r.bank_rad for r in self.rows])
        air = np.stack([r.airspeed_cmd_mps for r in self.rows])
        return bank, air, np.array([r.modes for r in self.rows])

    def arrays(self) -> dict[str, np.ndarray]:
        """Everything flown.npz holds, per sample and vehicle (every vehicle of the swarm,
        heard or not: ``vehicle_time_s`` is NaN for one never heard), and the system ids."""
        ctl, why, obst = self.control_states()
        bank, air, mode = self.commands()
        return {
            "active": self.active(), "commanded": self.commanded(),
            "vehicle_time_s": self.vehicle_times(), "service_time_s": self.service_times(),
            "input_hz": self.input_rates(), "ids": np.array(self.rows[0].ids), "control": ctl,
            "why": why, "obstacle": obst, "mode": mode, "bank_cmd_rad": bank,
            "airspeed_cmd_mps": air,
        }  # fmt: skip

    def vehicle_times(self) -> np.ndarray:
        """(K, n) each vehicle's own clock (time_boot) of the fix used at each sample."""
        n = len(self.rows[0].ids)
        return np.stack([r.vehicle_time_s if r.vehicle_time_s is not None else np.full(n, np.nan)
                         for r in self.rows])  # fmt: skip

    def service_times(self) -> np.ndarray:
        """(K,) the service clock at each sample."""
        return np.array([r.t for r in self.rows])
