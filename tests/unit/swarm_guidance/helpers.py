"""Small builders shared by the swarm_guidance unit tests."""

from __future__ import annotations

import numpy as np

from swarm_guidance.params import AgentParams, ControllerParams, Gains, Saturation
from swarm_guidance.state import SwarmState, frame_from_heading


def agents(positions, headings_deg, speeds, pitches_deg=None) -> SwarmState:
    R = np.asarray(positions, dtype=float)
    h = np.deg2rad(np.asarray(headings_deg, dtype=float))
    p = np.zeros_like(h) if pitches_deg is None else np.deg2rad(np.asarray(pitches_deg, float))
    T, N, B = frame_from_heading(h, p)
    return SwarmState(R=R, T=T, N=N, B=B, u=np.asarray(speeds, dtype=float))


def params(model: str = "2d", scheme: str = "none", **gains: float) -> ControllerParams:
    return ControllerParams(
        agent=AgentParams(), gains=Gains(**gains), saturation=Saturation(scheme=scheme), model=model
    )


def only(**gains: float) -> dict[str, float]:
    """Gains with every term off except those given."""
    zero = {k: 0.0 for k in ("kc1", "kp1", "ko1", "kd", "kc2", "kp2", "ko2", "kc3", "kp3", "ko3")}
    zero.update(gains)
    return zero


def six_agent_toml(name: str, duration: float, waypoint: str, log_every: bool = True) -> str:
    """A scenario file's text: 2D run 1's six agents on two rings, one waypoint, dt 0.01 s;
    tests append the tables they are about."""
    log = "log_every = 1\n" if log_every else ""
    return (f'\nname = "{name}"\nmodel = "2d"\ndt = 0.01\nduration = {duration}\n{log}'
            f"[mission]\nwaypoints = [{waypoint}]\n[initial]\ncounts = [3, 3]\n"
            "radii = [40.0, 80.0]\nphases_deg = [0.0, 60.0]\ninformed = [1, 5]\n")
