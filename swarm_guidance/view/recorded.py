"""A recorded run as the view's frames: any folder that `simulate`, `fly` or `serve` wrote.

Every run folder has ``trajectory.npz`` (positions, frames, speeds, controls, λ2, V, the
waypoints and the waypoint index at each sample) and ``criteria.json``. A flown run (`fly`,
`serve`) adds ``flown.npz`` (:meth:`FlightRecorder.arrays`): who was fresh and commanded,
each vehicle's authority state, why, whether it was an obstacle, its input rate, mode, bank
and airspeed commands, and its system id (folders written before the view have only some of
these, and `fly` folders then only the masks). The
trajectory keeps only the vehicles heard at least once; ``flown.npz`` keeps every vehicle, so
its columns are matched by the vehicles whose clock (``vehicle_time_s``) was ever known.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm_guidance.errors import SwarmGuidanceError
from swarm_guidance.simulate import Trajectory
from swarm_guidance.view.frames import frame, implied_bank_deg, min_pair_distance

DEFAULT_SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios" / "thesis"

#: Samples of the trail overview at most (the page draws trails from it).
OVERVIEW_SAMPLES = 2000


class RunFolderError(SwarmGuidanceError, FileNotFoundError):
    """The folder is not a recorded run."""


@dataclass
class RecordedRun:
    """A run folder, read once; :meth:`frame` gives sample ``k`` as the live view's frame."""

    path: Path
    kind: str  # "simulate", "fly" or "serve"
    traj: Trajectory
    ids: list[int]
    sensing_range_m: float | None
    separation_m: float | None
    dmin: np.ndarray  # (K,) minimum pair distance of the live vehicles, m
    flown: dict[str, np.ndarray] = field(default_factory=dict)  # (K, n) columns

    @classmethod
    def load(cls, path: str | Path, sensing_range_m: float | None = None) -> RecordedRun:
        p = Path(path)
        tp = p / "trajectory.npz"
        if not tp.is_file():
            inner = sorted(q.parent.name for q in p.glob("*/trajectory.npz"))
            hint = f"; runs inside it: {', '.join(inner)}" if inner else ""
            raise RunFolderError(f"{p}: no trajectory.npz (not a simulate, fly or serve "
                                 f"folder){hint}")  # fmt: skip
        traj = Trajectory.load(str(tp))
        n = traj.R.shape[1]
        summ: dict[str, Any] = {}
        cp = p / "criteria.json"
        if cp.is_file():
            summ = json.loads(cp.read_text())
        if sensing_range_m is None:
            sensing_range_m = summ.get("sensing_range_m") or _scenario_range(summ.get("scenario"))
        separation = summ.get("separation_m")
        flown: dict[str, np.ndarray] = {}
        ids = list(range(1, n + 1))
        kind = "simulate"
        fp = p / "flown.npz"
        if fp.is_file():
            with np.load(fp) as z:
                raw = {k: z[k] for k in z.files}
            kind = "fly" if summ.get("flown") else "serve"
            keep = np.ones(raw["active"].shape[1], dtype=bool)
            if raw["active"].shape[1] != n and "vehicle_time_s" in raw:
                keep = np.isfinite(raw["vehicle_time_s"]).any(axis=0)
            if int(keep.sum()) == n and raw["active"].shape[0] == traj.t.shape[0]:
                if "ids" in raw:
                    ids = [int(s) for s in raw["ids"][keep]]
                for k in ("active", "commanded", "obstacle", "control", "why", "input_hz",
                          "mode", "bank_cmd_rad", "airspeed_cmd_mps"):
                    if k in raw:
                        flown[k] = raw[k][:, keep]
        live = flown.get("active")
        dmin = np.array([min_pair_distance(traj.R[k] if live is None else traj.R[k][live[k]])
                         for k in range(traj.t.shape[0])])  # fmt: skip
        return cls(p, kind, traj, ids, sensing_range_m, separation, dmin, flown)

    @property
    def n_samples(self) -> int:
        return int(self.traj.t.shape[0])

    def meta(self) -> dict[str, Any]:
        tr = self.traj
        return {
            "kind": "recorded", "run": self.kind, "name": self.path.name, "ids": self.ids,
            "informed": [bool(x) for x in tr.informed.tolist()],
            "waypoints": np.round(tr.waypoints_m, 2).tolist(),
            "switch_radius_m": None, "sensing_range_m": self.sensing_range_m,
            "separation_m": self.separation_m, "samples": self.n_samples,
            "duration_s": float(tr.t[-1]),
            "bank": "commanded" if "bank_cmd_rad" in self.flown
            else "implied by the yaw rate: atan(u r / g)",
        }  # fmt: skip

    def frame(self, k: int) -> dict[str, Any]:
        """Sample ``k`` (clipped to the run) as a frame."""
        k = min(max(int(k), 0), self.n_samples - 1)
        tr, fl = self.traj, self.flown
        active = fl["active"][k] if "active" in fl else None
        commanded = fl["commanded"][k] if "commanded" in fl else None
        member = None if active is None else active & (commanded if commanded is not None
                                                        else active)  # fmt: skip
        if "obstacle" in fl:  # serve records who flew the law: the others were obstacles
            member = active & ~fl["obstacle"][k]
        f = frame(
            t=float(tr.t[k]), ids=self.ids, R=tr.R[k], T=tr.T[k], u=tr.u[k], informed=tr.informed,
            waypoint=int(tr.waypoint_index[k]), lambda2=float(tr.lambda2[k]), V=float(tr.V[k]),
            sensing_range_m=self.sensing_range_m, fresh=active, member=member,
            commanded=commanded, obstacle=fl["obstacle"][k] if "obstacle" in fl else None,
            control=list(fl["control"][k]) if "control" in fl else None,
            why=list(fl["why"][k]) if "why" in fl else None,
            input_hz=fl["input_hz"][k] if "input_hz" in fl else None,
            mode=list(fl["mode"][k]) if "mode" in fl else None,
            bank_deg=np.degrees(fl["bank_cmd_rad"][k]) if "bank_cmd_rad" in fl
            else implied_bank_deg(tr.u[k], tr.r[k]),
            airspeed_cmd_mps=fl["airspeed_cmd_mps"][k] if "airspeed_cmd_mps" in fl else None,
        )  # fmt: skip
        f["k"] = k
        return f

    def overview(self) -> dict[str, Any]:
        """The whole run for the charts (every sample) and the trails (at most
        OVERVIEW_SAMPLES samples): t, lambda2, V, dmin, waypoint (K,); trail x, y (K', n)."""
        tr = self.traj
        every = max(1, math.ceil(self.n_samples / OVERVIEW_SAMPLES))

        def col(x: np.ndarray, d: int) -> Any:
            r = np.round(np.asarray(x, dtype=np.float64), d).astype(object)
            r[~np.isfinite(np.asarray(x, dtype=np.float64))] = None
            return r.tolist()

        return {
            "t": col(tr.t, 3), "lambda2": col(tr.lambda2, 4), "V": col(tr.V, 3),
            "dmin": col(self.dmin, 2), "waypoint": tr.waypoint_index.astype(int).tolist(),
            "trail": {"every": every, "t": col(tr.t[::every], 3),
                      "x": col(tr.R[::every, :, 0], 1), "y": col(tr.R[::every, :, 1], 1)},
        }  # fmt: skip


def _scenario_range(name: Any) -> float | None:
    """The sensing range of a reference scenario by name (runs written before criteria.json
    carried it)."""
    if not isinstance(name, str):
        return None
    p = DEFAULT_SCENARIOS / f"{name}.toml"
    if not p.is_file():
        return None
    from swarm_guidance.scenario import load_scenario

    try:
        return float(load_scenario(p).params.agent.sensing_range)
    except (SwarmGuidanceError, ValueError, OSError):
        return None
