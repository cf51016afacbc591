"""Static parameters of the swarm: agent limits, gains and saturation (docs/design/law.md §3,
§5, §7).

All parameters are frozen dataclasses; they never change during a run. Dynamic state lives in
:class:`swarm_guidance.state.SwarmState`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from swarm_guidance.errors import ParameterError

#: Names of the four control terms, in the order they are stored (last axis of the term arrays).
TERMS: tuple[str, str, str, str] = ("consensus", "apf", "target", "damping")
CONSENSUS, APF, TARGET, DAMPING = 0, 1, 2, 3

SCHEMES = ("none", "post", "pre", "progressive")


@dataclass(frozen=True)
class AgentParams:
    """Physical parameters and performance limits of one agent type (law.md §7)."""

    wingspan: float = 2.0  # r0, m
    sensing_range: float = 150.0  # r_sen, m
    separation: float = 20.0  # r_sep, m
    cruise_speed: float = 10.0  # u_crs, m/s
    max_speed: float = 25.0  # u_max, m/s
    max_accel: float = 5.0  # Ua, m/s^2
    max_yaw_rate: float = 2.0  # Ur, rad/s
    max_pitch_rate: float = 2.0  # Uq, rad/s

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"agent.{name} must be a finite positive number, got {value}")
        if self.separation <= self.wingspan:
            raise ParameterError(
                f"agent.separation ({self.separation}) must exceed agent.wingspan ({self.wingspan})"
            )


@dataclass(frozen=True)
class Gains:
    """Controller gains (law.md §3, §9). ``b`` of the APF is derived, see :func:`apf_b`."""

    kc1: float = 5.0
    kp1: float = 0.1
    ko1: float = 0.008
    kd: float = 10.0
    kc2: float = 6.0
    kp2: float = 0.006
    ko2: float = 0.003
    kc3: float = 0.0
    kp3: float = 0.0
    ko3: float = 0.0
    apf_a: float = 2.0
    apf_c: float = 50.0

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"gains.{name} must be a finite number >= 0, got {value}")
        if self.apf_c <= 0:
            raise ParameterError(f"gains.apf_c must be > 0, got {self.apf_c}")


@dataclass(frozen=True)
class Saturation:
    """Control saturation scheme (law.md §5).

    shares: fraction of each limit given to each term by ``pre`` (order of :data:`TERMS`).
    priority: order in which ``pre`` clips terms and hands unused share on.
    order: order in which ``progressive`` adds the terms.
    """

    scheme: str = "none"
    shares: tuple[float, float, float, float] = (0.25, 0.25, 0.25, 0.25)
    priority: tuple[str, ...] = ("consensus", "target", "apf", "damping")
    order: tuple[str, ...] = ("apf", "consensus", "target", "damping")

    def __post_init__(self) -> None:
        if self.scheme not in SCHEMES:
            raise ParameterError(f"saturation.scheme must be one of {SCHEMES}, got {self.scheme!r}")
        if len(self.shares) != 4 or any(not (math.isfinite(s) and s >= 0) for s in self.shares):
            raise ParameterError(f"saturation.shares must be 4 numbers >= 0, got {self.shares}")
        if abs(sum(self.shares) - 1.0) > 1e-9:
            raise ParameterError(f"saturation.shares must sum to 1, got {sum(self.shares)}")
        for name in ("priority", "order"):
            seq = getattr(self, name)
            if sorted(seq) != sorted(TERMS):
                raise ParameterError(
                    f"saturation.{name} must name each of {TERMS} once, got {list(seq)}"
                )

    @property
    def priority_index(self) -> tuple[int, ...]:
        return tuple(TERMS.index(t) for t in self.priority)

    @property
    def order_index(self) -> tuple[int, ...]:
        return tuple(TERMS.index(t) for t in self.order)


@dataclass(frozen=True)
class Extensions:
    """Remedies for weaknesses the thesis leaves open (docs/design/law.md §10); all off by default,
    so the reference runs stay the thesis's.

    smooth_band_m: neighbour weights fall smoothly (raised cosine) from 1 to 0 over the last
        ``smooth_band_m`` before r_sen, so a neighbour entering or leaving the sensing radius
        no longer makes the consensus and APF terms jump (§10.1).
    apf_deadband_m: the APF is zero within ``apf_deadband_m`` of r_sep (§10.2).
    altitude_gain: an altitude consensus term in the pitch law,
        -k_alt_i sum_j (z_i - z_j), added to the pitch consensus term (§10.4, 3D only);
        scaled by the gain function like the other consensus gains.
    min_speed: a minimum (stall) speed: below it a negative acceleration is not applied (§10.5).
    knn: consider only the ``knn`` nearest neighbours within r_sen (0: all of them); the
        graph becomes directed (§10.3, docs/future-work.md).
    shrink_to_m, shrink_time_s: a software sensing radius that shrinks from r_sen towards
        ``shrink_to_m`` as r_end + (r_sen - r_end) exp(-t / shrink_time_s) (§10.3; 0: off).
    blend_rate, blend_steps, blend_time_s: after a change of its neighbourhood an agent blends
        from an extrapolation of its previous control into the new one with weight
        exp(-blend_rate tau) for tau < blend_time_s (λ, k, δ_d of §10.1; the extrapolation's
        slope is taken over the last ``blend_steps`` steps). Off while blend_time_s is 0.
    max_flight_path_deg: an aircraft's climb and dive limit (3D): an agent whose flight path
        is at ±max_flight_path_deg gets no pitch rate that would steepen it (§10.6, 0: off;
        ``gap.matched`` sets it from the aircraft's climb and sink limits).
    """

    smooth_band_m: float = 0.0
    apf_deadband_m: float = 0.0
    altitude_gain: float = 0.0
    min_speed: float = 0.0
    knn: float = 0.0
    shrink_to_m: float = 0.0
    shrink_time_s: float = 0.0
    blend_rate: float = 0.0
    blend_steps: float = 1.0
    blend_time_s: float = 0.0
    max_flight_path_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"extensions.{name} must be a finite number >= 0, got {value}")
        for name in ("knn", "blend_steps"):
            value = getattr(self, name)
            if value != int(value):
                raise ParameterError(f"extensions.{name} must be a whole number, got {value}")
        if self.blend_steps < 1:
            raise ParameterError(f"extensions.blend_steps must be >= 1, got {self.blend_steps}")
        if (self.shrink_to_m > 0) != (self.shrink_time_s > 0):
            raise ParameterError(
                "extensions.shrink_to_m and extensions.shrink_time_s go together: give both "
                f"or neither, got {self.shrink_to_m} and {self.shrink_time_s}"
            )
        if self.max_flight_path_deg >= 90.0:
            raise ParameterError("extensions.max_flight_path_deg must be below 90, got "
                                 f"{self.max_flight_path_deg}")
        if self.blend_rate > 0 and self.blend_time_s == 0:
            raise ParameterError("extensions.blend_rate needs extensions.blend_time_s > 0")

    @property
    def blending(self) -> bool:
        """The blend of §10.1 is on."""
        return self.blend_time_s > 0

    def software_radius(self, r_sen: float, t: float) -> float:
        """The software sensing radius at time t, m: r_sen unless shrinking is on."""
        if self.shrink_to_m <= 0:
            return r_sen
        return self.shrink_to_m + (r_sen - self.shrink_to_m) * math.exp(-t / self.shrink_time_s)

    @property
    def active(self) -> bool:
        return self != Extensions()


@dataclass(frozen=True)
class ControllerParams:
    """Everything the control law needs besides the state."""

    agent: AgentParams = field(default_factory=AgentParams)
    gains: Gains = field(default_factory=Gains)
    saturation: Saturation = field(default_factory=Saturation)
    model: str = "2d"  # "2d" (q forced to 0) or "3d"
    extensions: Extensions = field(default_factory=Extensions)

    def __post_init__(self) -> None:
        if self.model not in ("2d", "3d"):
            raise ParameterError(f"model must be '2d' or '3d', got {self.model!r}")
        if self.extensions.smooth_band_m >= self.agent.sensing_range:
            raise ParameterError("extensions.smooth_band_m must be less than the sensing range")
        ext = self.extensions
        if ext.shrink_to_m >= self.agent.sensing_range:
            raise ParameterError("extensions.shrink_to_m must be less than the sensing range")
        if 0 < ext.shrink_to_m <= ext.smooth_band_m:
            raise ParameterError("extensions.shrink_to_m must exceed extensions.smooth_band_m")

    @property
    def apf_b(self) -> float:
        return apf_b(self.gains.apf_a, self.gains.apf_c, self.agent.wingspan, self.agent.separation)

    @property
    def limits(self) -> tuple[float, float, float]:
        """(Ua, Ur, Uq)."""
        a = self.agent
        return (a.max_accel, a.max_yaw_rate, a.max_pitch_rate)


def apf_b(a: float, c: float, r0: float, r_sep: float) -> float:
    """APF repulsion coefficient fixed by g(r_sep) = 0: b = a exp((r_sep - r0)^2 / c) (law.md
    §3)."""
    return a * math.exp((r_sep - r0) ** 2 / c)
