"""Rejoin: a follower that has lost every neighbour steers back towards where the swarm is.

The thesis's law gives an agent with no neighbour nothing to do but fly on at cruise speed (an
uninformed agent has no target term): a flown follower that drifts out of the sensing radius
is lost for good. In flight the service therefore remembers, for each vehicle, where its
neighbours were when it last had any (their centroid and mean velocity), and a follower alone
for longer than ``after_s`` steers towards that point propagated to now, within the law's
limits, until it has neighbours again. What it remembers is what it sensed, as a decentralised
agent would; at the service's first view of the swarm the memory is the whole swarm's.

``hold_at`` acts before that: a follower whose nearest neighbour is farther than ``hold_at``
times the sensing range is about to be alone, and steers towards the centroid of the
neighbours it still has, until one is nearer again. An aircraft that cannot fly the law's
vertical manoeuvres (a climb the point mass makes at 60 degrees, the aircraft at 12) drifts
out of its last links slowly; turning towards them while they are still sensed keeps them
(docs/flown-gap.md).

Kinematic reference runs keep the thesis's law; this is a flight remedy, on by default in
``fly`` and ``serve`` (``--no-rejoin``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RejoinConfig:
    """after_s: how long a follower must have had no neighbour before it steers back.
    hold_at: the fraction of the sensing range beyond which a follower's nearest neighbour
    makes it steer towards its neighbours while it still has them (None: only once alone).
    0.8 keeps the flown 3D run 2 connected (docs/flown-gap.md, "Holding on")."""

    enabled: bool = True
    after_s: float = 3.0
    hold_at: float | None = 0.8

    def __post_init__(self) -> None:
        if not self.after_s >= 0:
            raise ValueError(f"rejoin after_s must be >= 0, got {self.after_s}")
        if self.hold_at is not None and not 0.0 < self.hold_at <= 1.0:
            raise ValueError(f"rejoin hold_at must be in (0, 1], got {self.hold_at}")


def rejoin_controls(
    R: Array, T: Array, N: Array, B: Array, u: Array, goal: Array,
    limits: tuple[float, float, float], planar: bool,
) -> tuple[Array, Array, Array]:  # fmt: skip
    """(a, r, q) steering each agent towards its goal, within the limits (Ua, Ur, Uq).

    R, T, N, B, goal: (n, 3) ENU; u: (n,). Turn (and pitch) towards the goal, at the full
    rate once it is abeam or behind; speed up while it is ahead, slow down while behind (a
    tighter turn). planar: no pitch command.
    """
    Ua, Ur, Uq = limits
    d = goal - R
    dist = np.linalg.norm(d, axis=1, keepdims=True)
    dh = np.where(dist > 1e-9, d / np.maximum(dist, 1e-300), T)
    ahead = np.einsum("ij,ij->i", dh, T)
    side = np.einsum("ij,ij->i", dh, N)
    up = np.einsum("ij,ij->i", dh, B)
    behind = ahead < 0.0
    # behind: the full rate, towards the goal's side (left when exactly behind)
    r = np.where(behind, Ur * np.where(side < 0.0, -1.0, 1.0), Ur * side)
    q = np.zeros_like(r) if planar else np.where(behind, Uq * np.sign(up), Uq * up)
    a = Ua * ahead
    return np.clip(a, -Ua, Ua), np.clip(r, -Ur, Ur), np.clip(q, -Uq, Uq)


class RejoinMemory:
    """Where each vehicle's neighbours were when it last had any, and how long it has been
    alone (service time, s)."""

    def __init__(self, config: RejoinConfig):
        self.config = config
        self.seen: dict[int, tuple[Array, Array, float]] = {}  # centroid, mean velocity, when
        self.alone_since: dict[int, float] = {}

    def update(
        self,
        ids: list[int],
        R: Array,
        V: Array,
        pairs: NDArray[np.intp],
        informed: NDArray[np.bool_],
        now: float,
        sensing_range: float = math.inf,
    ) -> tuple[NDArray[np.intp], Array]:
        """Take this tick's graph of the n members (R, V (n, 3), pairs (k, 2)); returns the
        rows of the followers that must rejoin or hold on, and their goals (m, 3)."""
        n = len(ids)
        hold = self.config.hold_at
        nearest = np.full(n, math.inf)
        if hold is not None and pairs.size:
            d = np.linalg.norm(R[pairs[:, 0]] - R[pairs[:, 1]], axis=1)
            np.minimum.at(nearest, pairs[:, 0], d)
            np.minimum.at(nearest, pairs[:, 1], d)
        src = np.concatenate([pairs[:, 0], pairs[:, 1]]) if pairs.size else np.zeros(0, int)
        dst = np.concatenate([pairs[:, 1], pairs[:, 0]]) if pairs.size else np.zeros(0, int)
        deg = np.bincount(src, minlength=n).astype(float)
        nbr_sum = np.stack([np.bincount(src, weights=R[dst, c], minlength=n) for c in range(3)], 1)
        vel_sum = np.stack([np.bincount(src, weights=V[dst, c], minlength=n) for c in range(3)], 1)
        new = [s for s in ids if s not in self.seen]
        if new:  # a vehicle's first view of the swarm: the whole of it
            c, v = R.mean(axis=0), V.mean(axis=0)
            for s in new:
                self.seen[s] = (c.copy(), v.copy(), now)
        # the neighbours' centroid and mean velocity of every vehicle that has neighbours, in
        # two divisions (each row is the quotient a row's own division gives)
        has = deg > 0
        one = np.where(has, deg, 1.0)[:, None]
        centroid, mean_v = nbr_sum / one, vel_sum / one
        rows, goals = [], []
        for k, s in enumerate(ids):
            if has[k]:
                self.seen[s] = (centroid[k], mean_v[k], now)
                self.alone_since.pop(s, None)
                if (self.config.enabled and hold is not None and not informed[k]
                        and nearest[k] > hold * sensing_range):  # fmt: skip
                    rows.append(k)
                    goals.append(self.seen[s][0])
                continue
            since = self.alone_since.setdefault(s, now)
            if not self.config.enabled or informed[k]:
                continue
            if now - since >= self.config.after_s:
                c, v, t = self.seen[s]
                rows.append(k)
                goals.append(c + v * (now - t))
        return np.array(rows, dtype=np.intp), np.array(goals).reshape(-1, 3)
