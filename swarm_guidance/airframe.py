"""Airframe files (TOML): the trims, energy-controller gains and limits of one aircraft type.

An airframe file is data, never code::

    name = "x8"
    description = "..."

    [attitude]            # fields of AttitudeStrategy: trims, schedules, gains, the floor
    trim_airspeed_mps = 11.0
    trim_throttle = 0.546
    trim_pitch_deg = 8.3

    [limits]              # fields of VehicleLimits: what every setpoint stays within
    min_airspeed_mps = 10.5
    max_bank_deg = 35.0

Both tables are optional; a field not given keeps its default. :func:`load_airframe` validates
the file: an unknown table or field, a value that is not a finite number, or a combination the
strategy or the limits refuse raises :class:`AirframeError` naming the file and the field.
``serve --airframe FILE`` reads one; its command-line trims and limits override the file's.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from swarm_guidance.errors import ParameterError, SwarmGuidanceError

__all__ = ["AIRFRAMES", "Airframe", "AirframeError", "load_airframe"]

#: The airframe files shipped with the project.
AIRFRAMES = Path(__file__).resolve().parent.parent / "airframes"

TOP_KEYS = {"name", "description", "attitude", "limits"}


class AirframeError(SwarmGuidanceError, ValueError):
    """An airframe file is malformed; the message names the file and the field."""

    def __init__(self, message: str, *, path: str | None = None, field: str | None = None):
        self.path = path
        self.field = field
        where = ": ".join(p for p in (path, field) if p)
        super().__init__(f"{where}: {message}" if where else message)


@dataclass(frozen=True)
class Airframe:
    """A validated airframe file: the fields it sets, by table (values as given)."""

    name: str
    description: str = ""
    attitude: dict[str, float] = field(default_factory=dict)
    limits: dict[str, float] = field(default_factory=dict)
    source: Path | None = None

    def strategy(self, **overrides: float) -> Any:
        """The :class:`~swarm_guidance.service.adapters.AttitudeStrategy` of this airframe,
        with ``overrides`` (e.g. the command line's trims) on top of the file's fields."""
        from swarm_guidance.service.adapters import AttitudeStrategy

        return AttitudeStrategy(**{**self.attitude, **overrides})

    def vehicle_limits(self, **overrides: float) -> Any:
        """The :class:`~swarm_guidance.service.setpoints.VehicleLimits`, with ``overrides``."""
        from swarm_guidance.service.setpoints import VehicleLimits

        return VehicleLimits(**{**self.limits, **overrides})


def load_airframe(path: str | Path) -> Airframe:
    """Read and validate an airframe file. A bare name (no folder, no suffix) is looked up
    among the shipped files (``airframes/NAME.toml``)."""
    p = Path(path)
    if not p.exists() and p.parent == Path(".") and not p.suffix:
        p = AIRFRAMES / f"{p.name}.toml"
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise AirframeError(f"cannot read file: {e.strerror}", path=str(p)) from e
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise AirframeError(f"not valid TOML: {e}", path=str(p)) from e
    return airframe_from_dict(data, source=p)


def airframe_from_dict(data: dict[str, Any], source: Path | None = None) -> Airframe:
    """Validate an airframe given as a parsed TOML document (see :func:`load_airframe`)."""
    from swarm_guidance.service.adapters import AttitudeStrategy
    from swarm_guidance.service.setpoints import VehicleLimits

    where = str(source) if source is not None else None

    def err(field_name: str, msg: str) -> AirframeError:
        return AirframeError(msg, path=where, field=field_name)

    extra = sorted(set(data) - TOP_KEYS)
    if extra:
        raise err(extra[0], f"unknown key; expected one of {sorted(TOP_KEYS)}")
    name = data.get("name", source.stem if source is not None else "airframe")
    desc = data.get("description", "")
    for key, v in (("name", name), ("description", desc)):
        if not isinstance(v, str):
            raise err(key, f"expected a string, got {v!r}")
    tables: dict[str, dict[str, float]] = {}
    for key, cls in (("attitude", AttitudeStrategy), ("limits", VehicleLimits)):
        t = data.get(key, {})
        if not isinstance(t, dict):
            raise err(key, f"expected a table, got {type(t).__name__}")
        allowed = {f.name for f in fields(cls)}
        unknown = sorted(set(t) - allowed)
        if unknown:
            raise err(f"{key}.{unknown[0]}", f"unknown field; expected one of {sorted(allowed)}")
        kw: dict[str, float] = {}
        for k, v in t.items():
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise err(f"{key}.{k}", f"expected a finite number, got {v!r}")
            kw[k] = float(v)
        try:
            cls(**kw)
        except ParameterError as e:  # a combination refused: name the table and the reason
            raise err(key, str(e)) from e
        tables[key] = kw
    return Airframe(name=name, description=desc, attitude=tables["attitude"],
                    limits=tables["limits"], source=source)  # fmt: skip
