"""A recorded run as a Rerun recording (``.rrd``): the run in 3D on a time line.

Rerun's viewer (``rerun run.rrd``, from the same ``rerun-sdk`` package; it runs offline)
gives what our own page does not: a 3D view to orbit, any time range scrubbed, every logged
quantity plotted and selectable. Entities, in ENU metres (z up):

- ``world/aircraft``: one point per vehicle, coloured by role (informed red, follower blue,
  not under command grey), labelled with its system id; ``world/heading``: its velocity
  direction (an arrow of ``HEADING_ARROW_S`` seconds of flight); ``world/trails``: the last
  ``TRAIL_S`` seconds of each track;
- ``world/sensing``: the sensing graph's edges (:func:`swarm_guidance.view.frames.frame`);
- ``world/waypoints`` (static) and ``world/current_waypoint``;
- ``plots/lambda2``, ``plots/V``, ``plots/min_distance``: the view's three series.

The time line is ``time`` (run time, s). ``rerun-sdk`` is an optional extra
(``pip install 'swarm-guidance[rerun]'``): its wheel carries the viewer and weighs about
190 MB, which nothing else in the project needs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from swarm_guidance.errors import SwarmGuidanceError

TRAIL_S = 30.0
HEADING_ARROW_S = 2.0
#: Samples written at most (a long run is thinned evenly).
MAX_SAMPLES = 3000

INFORMED = (214, 39, 40)
FOLLOWER = (31, 119, 180)
FREE = (158, 158, 158)
EDGE = (44, 160, 44)
WAYPOINT = (255, 213, 79)


class RerunMissing(SwarmGuidanceError, ImportError):
    """rerun-sdk is not installed."""


def _rerun() -> Any:
    try:
        import rerun
    except ImportError as e:
        raise RerunMissing("the Rerun export needs rerun-sdk: "
                           "pip install 'swarm-guidance[rerun]'") from e  # fmt: skip
    return rerun


def write_rrd(run: Any, path: str | Path, *, every: int = 1) -> Path:
    """Write a :class:`swarm_guidance.view.recorded.RecordedRun` as a Rerun recording.

    every: write every k-th sample (at least as many as keep MAX_SAMPLES). The file is
    complete, footer included, when this returns.
    """
    rr = _rerun()
    p = Path(path)
    n_k = run.n_samples
    step = max(int(every), math.ceil(n_k / MAX_SAMPLES), 1)
    rec = rr.RecordingStream("swarm-guidance", recording_id=f"{run.path.name}-{n_k}")
    rec.save(str(p))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    wps = np.asarray(run.traj.waypoints_m, dtype=np.float64)
    rec.log("world/waypoints", rr.Points3D(wps, radii=3.0, colors=[WAYPOINT] * len(wps),
                                           labels=[f"WP{k + 1}" for k in range(len(wps))]),
            static=True)  # fmt: skip
    for name, color in (("lambda2", (21, 101, 192)), ("V", (106, 27, 154)),
                        ("min_distance", (239, 108, 0))):  # fmt: skip
        rec.log(f"plots/{name}", rr.SeriesLines(colors=[color], names=[name]), static=True)
    t = run.traj.t
    R = run.traj.R
    labels = [str(s) for s in run.ids]
    trail_every = max(1, step)
    for k in range(0, n_k, step):
        f = run.frame(k)
        rec.set_time("time", duration=float(t[k]))
        Rk = R[k]
        ok = np.isfinite(Rk).all(axis=1)
        free = np.zeros(len(ok), dtype=bool)
        if f["commanded"] is not None:
            free |= ~np.asarray(f["commanded"], dtype=bool)
        if f["obstacle"] is not None:
            free |= np.asarray(f["obstacle"], dtype=bool)
        colors = [FREE if fr else INFORMED if inf else FOLLOWER
                  for fr, inf in zip(free, f["informed"], strict=True)]  # fmt: skip
        keep = np.flatnonzero(ok)
        rec.log("world/aircraft", rr.Points3D(Rk[keep], radii=2.0,
                                              colors=[colors[i] for i in keep],
                                              labels=[labels[i] for i in keep]))  # fmt: skip
        vel = run.traj.T[k] * run.traj.u[k][:, None] * HEADING_ARROW_S
        rec.log("world/heading", rr.Arrows3D(origins=Rk[keep], vectors=vel[keep],
                                             colors=[colors[i] for i in keep]))  # fmt: skip
        edges = [[Rk[i], Rk[j]] for i, j in f["edges"]]
        rec.log("world/sensing", rr.LineStrips3D(edges, colors=[EDGE] * len(edges), radii=0.3))
        lo = int(np.searchsorted(t, t[k] - TRAIL_S))
        strips = []
        for i in keep:
            tr = R[lo : k + 1 : trail_every, i]
            tr = tr[np.isfinite(tr).all(axis=1)]
            if len(tr) >= 2:
                strips.append(np.vstack([tr, Rk[i]]))
        rec.log("world/trails", rr.LineStrips3D(strips, radii=0.2))
        rec.log("world/current_waypoint", rr.Points3D(wps[f["waypoint"] : f["waypoint"] + 1],
                                                      radii=6.0, colors=[WAYPOINT]))  # fmt: skip
        for name, v in (("lambda2", f["lambda2"]), ("V", f["V"]), ("min_distance", f["dmin"])):
            if v is not None:
                rec.log(f"plots/{name}", rr.Scalars(float(v)))
    rec.flush()
    rec.disconnect()  # the footer (rerun's chunk index) is written when the file closes
    return p
