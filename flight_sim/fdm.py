"""JSBSim flight dynamics models, many in one process, read and written as arrays.

:class:`FdmBank` owns one ``jsbsim.FGFDMExec`` per aircraft. It writes the normalised surface
and throttle commands, steps every FDM by one ``dt`` and gathers the state into
:class:`FdmState`, a struct of ``(n_aircraft,)`` arrays in SI units. Property nodes are looked up
once, so a step costs one ``run()`` plus a few node reads per aircraft.

Frames: attitude is the aircraft body frame against local NED (roll φ, pitch θ, yaw ψ, rad);
body rates p, q, r in rad/s; ground velocity in NED, m/s; position geodetic (deg, m AMSL).
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import jsbsim
import numpy as np
from numpy.typing import NDArray

from flight_sim.errors import AircraftError

FT = 0.3048
"""Metres per foot."""
KT = 0.514444
"""Metres per second per knot."""
LBF = 4.4482216
"""Newtons per pound-force."""
PSF = 47.880259
"""Pascal per pound per square foot."""

FloatArray = NDArray[np.float64]

# Property read per aircraft per step, in the order of FdmState's fields, with their scale to SI.
_READ: tuple[tuple[str, str, float], ...] = (
    ("lat_deg", "position/lat-geod-deg", 1.0),
    ("lon_deg", "position/long-gc-deg", 1.0),
    ("alt_m", "position/h-sl-ft", FT),
    ("roll_rad", "attitude/phi-rad", 1.0),
    ("pitch_rad", "attitude/theta-rad", 1.0),
    ("yaw_rad", "attitude/psi-rad", 1.0),
    ("p_rps", "velocities/p-rad_sec", 1.0),
    ("q_rps", "velocities/q-rad_sec", 1.0),
    ("r_rps", "velocities/r-rad_sec", 1.0),
    ("airspeed_mps", "velocities/vt-fps", FT),
    ("qbar_pa", "aero/qbar-psf", PSF),
    ("alpha_rad", "aero/alpha-rad", 1.0),
    ("beta_rad", "aero/beta-rad", 1.0),
    ("v_north_mps", "velocities/v-north-fps", FT),
    ("v_east_mps", "velocities/v-east-fps", FT),
    ("v_down_mps", "velocities/v-down-fps", FT),
    ("ay_mps2", "accelerations/Ny", 9.80665),
    ("throttle", "fcs/throttle-pos-norm", 1.0),
    ("agl_m", "position/h-agl-ft", FT),
)

_Setter = Callable[[float], object]
_StepOps = tuple[_Setter, _Setter, _Setter, _Setter, Callable[[], bool]]
"""Per aircraft: aileron, elevator, rudder and throttle setters, then ``run``."""


def _ignore(value: float) -> None:
    """Setter of a frozen aircraft."""


def _no_run() -> bool:
    """``run`` of a frozen aircraft."""
    return True


_WRITE: tuple[str, ...] = (
    "fcs/aileron-cmd-norm",
    "fcs/elevator-cmd-norm",
    "fcs/rudder-cmd-norm",
    "fcs/throttle-cmd-norm",
)


@dataclass(frozen=True)
class FdmState:
    """State of ``n_aircraft`` FDMs; every field is an ``(n_aircraft,)`` float array.

    Angles in rad, rates in rad/s, speeds in m/s, ``qbar_pa`` dynamic pressure in Pa,
    ``ay_mps2`` body lateral specific force (m/s², positive right), ``throttle`` in [0, 1],
    ``agl_m`` height above the terrain.
    """

    lat_deg: FloatArray
    lon_deg: FloatArray
    alt_m: FloatArray
    roll_rad: FloatArray
    pitch_rad: FloatArray
    yaw_rad: FloatArray
    p_rps: FloatArray
    q_rps: FloatArray
    r_rps: FloatArray
    airspeed_mps: FloatArray
    qbar_pa: FloatArray
    alpha_rad: FloatArray
    beta_rad: FloatArray
    v_north_mps: FloatArray
    v_east_mps: FloatArray
    v_down_mps: FloatArray
    ay_mps2: FloatArray
    throttle: FloatArray
    agl_m: FloatArray

    def row(self, index: int) -> FloatArray:
        """Aircraft ``index``'s state as one row, fields in order."""
        return np.array([float(getattr(self, f)[index]) for f in FIELDS])

    @classmethod
    def from_rows(cls, rows: FloatArray) -> FdmState:
        """Build from an ``(n_aircraft, n_fields)`` array in SI units, columns as the fields."""
        return cls(*(np.ascontiguousarray(rows[:, k]) for k in range(rows.shape[1])))


FIELDS: tuple[str, ...] = tuple(name for name, _, _ in _READ)
"""FdmState's fields, in row order."""


def own_aircraft_dir() -> Path:
    """Folder of this project's JSBSim aircraft (``aircraft/<name>/<name>.xml``)."""
    return Path(__file__).resolve().parent / "aircraft"


def available_aircraft() -> list[str]:
    """Names of every aircraft that can be flown: this project's and JSBSim's shipped ones."""
    names: set[str] = set()
    for root in (own_aircraft_dir(), Path(jsbsim.get_default_root_dir()) / "aircraft"):
        if root.is_dir():
            names.update(p.name for p in root.iterdir() if (p / f"{p.name}.xml").is_file())
    return sorted(names)


def _quiet() -> None:
    # JSBSim prints a banner and load messages at debug level 1.
    jsbsim.FGJSBBase().debug_lvl = 0


@dataclass(frozen=True)
class InitialCondition:
    """Where one aircraft starts, airborne.

    ``lat_deg``/``lon_deg`` geodetic, ``alt_m`` AMSL, ``heading_rad`` true course from north,
    ``airspeed_mps`` true airspeed, ``roll_rad`` bank (positive right wing down),
    ``turn_rate_rps`` yaw rate of a steady turn (positive clockwise seen from above).
    ``pitch_rad`` and ``throttle`` the trim values for that flight condition.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_rad: float
    airspeed_mps: float
    roll_rad: float = 0.0
    turn_rate_rps: float = 0.0
    pitch_rad: float = 0.0
    throttle: float = 0.5
    terrain_m: float = 0.0
    """Terrain elevation AMSL under the aircraft, m (the ground its structure touches)."""


class FdmBank:
    """``n_aircraft`` JSBSim FDMs of one aircraft type, stepped together at ``dt_s``.

    Args:
        aircraft: model name, this project's (``x8``) or one shipped with JSBSim (``c172x``).
        n_aircraft: how many.
        dt_s: FDM step, s (1/120 by default).
    """

    def __init__(self, aircraft: str, n_aircraft: int, dt_s: float = 1.0 / 120.0) -> None:
        if n_aircraft < 0:
            raise AircraftError(f"n_aircraft must be >= 0, got {n_aircraft}")
        self.aircraft = aircraft
        self.dt_s = float(dt_s)
        _quiet()
        own = own_aircraft_dir()
        self._own = (own / aircraft / f"{aircraft}.xml").is_file()
        root = Path(jsbsim.get_default_root_dir())
        if not self._own and not (root / "aircraft" / aircraft / f"{aircraft}.xml").is_file():
            raise AircraftError(
                f"unknown aircraft {aircraft!r}; known: {', '.join(available_aircraft())}"
            )
        self._execs: list[jsbsim.FGFDMExec] = []
        self._reads: list[list[jsbsim.FGPropertyNode]] = []
        self._writes: list[list[jsbsim.FGPropertyNode]] = []
        self._getters: list[list[Callable[[], float]]] = []
        self._ops: list[_StepOps] = []
        self._frozen: dict[int, FloatArray] = {}
        self._scale = np.array([s for _, _, s in _READ])
        for _ in range(n_aircraft):
            self._add_exec()
        self.n_aircraft = n_aircraft
        # field by field (every aircraft's latitude, then every longitude, ...): the block
        # read reshapes to one contiguous row per field, FdmState's arrays without copies
        self._getters_flat = [g[k] for k in range(len(_READ)) for g in self._getters]
        self._scale_col = self._scale[:, np.newaxis]

    def _add_exec(self) -> None:
        fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir(), None)
        fdm.set_debug_level(0)
        if self._own:
            own = own_aircraft_dir()
            fdm.set_aircraft_path(str(own))
            fdm.set_engine_path(str(own / "engine"))
            fdm.set_systems_path(str(own / "systems"))
        if not fdm.load_model(self.aircraft):
            raise AircraftError(f"JSBSim could not load aircraft {self.aircraft!r}")
        fdm.set_dt(self.dt_s)
        pm = fdm.get_property_manager()
        self._execs.append(fdm)
        self._reads.append([self._node(pm, name) for _, name, _ in _READ])
        self._writes.append([self._node(pm, name) for name in _WRITE])
        # Bound methods, looked up once: the step loop is the simulator's hot path.
        self._getters.append([node.get_double_value for node in self._reads[-1]])
        a, e, r, t = (node.set_double_value for node in self._writes[-1])
        self._ops.append((a, e, r, t, fdm.run))

    def _node(self, pm: jsbsim.FGPropertyManager, name: str) -> jsbsim.FGPropertyNode:
        node = pm.get_node(name, False)
        if node is None:
            raise AircraftError(f"aircraft {self.aircraft!r} has no property {name!r}")
        return node

    @property
    def execs(self) -> list[jsbsim.FGFDMExec]:
        """The FDMs, for reading or writing any other property (wind, turbulence)."""
        return self._execs

    def initialise(self, index: int, ic: InitialCondition) -> None:
        """Place aircraft ``index`` airborne at ``ic`` and run JSBSim's initial step."""
        fdm = self._execs[index]
        fdm["ic/terrain-elevation-ft"] = ic.terrain_m / FT
        fdm["ic/lat-geod-deg"] = ic.lat_deg
        fdm["ic/long-gc-deg"] = ic.lon_deg
        fdm["ic/h-sl-ft"] = ic.alt_m / FT
        fdm["ic/psi-true-deg"] = np.degrees(ic.heading_rad)
        fdm["ic/phi-deg"] = np.degrees(ic.roll_rad)
        fdm["ic/theta-deg"] = np.degrees(ic.pitch_rad)
        fdm["ic/vt-kts"] = ic.airspeed_mps / KT
        fdm["ic/gamma-deg"] = 0.0
        # A steady turn at rate ω has body rates q = ω sin φ, r = ω cos φ.
        w = ic.turn_rate_rps
        fdm["ic/p-rad_sec"] = 0.0
        fdm["ic/q-rad_sec"] = w * np.sin(ic.roll_rad)
        fdm["ic/r-rad_sec"] = w * np.cos(ic.roll_rad)
        if not fdm.run_ic():
            raise AircraftError(f"JSBSim rejected the initial condition of aircraft {index}")
        fdm["propulsion/set-running"] = -1
        fdm["fcs/throttle-cmd-norm"] = ic.throttle

    def step(self, surfaces: FloatArray) -> None:
        """Write ``surfaces`` ``(n_aircraft, 4)`` = aileron, elevator, rudder in [-1, 1] and
        throttle in [0, 1], then advance every FDM by ``dt_s``. Non-finite entries are
        replaced by 0 (surfaces) so no NaN ever reaches JSBSim."""
        cmd = np.where(np.isfinite(surfaces), surfaces, 0.0).tolist()
        for (aileron, elevator, rudder, throttle, run), (a, e, r, t) in zip(
            self._ops, cmd, strict=True
        ):
            aileron(a)
            elevator(e)
            rudder(r)
            throttle(t)
            run()

    def step_read(self, surfaces: FloatArray, rows: slice | None = None) -> FdmState:
        """:meth:`step`, then :meth:`read`, in one pass: each aircraft's state is read as
        soon as its FDM has run, while its memory is still in the cache (with a few hundred
        aircraft, reading them all afterwards misses it at nearly every property).

        ``rows``: step and read only those aircraft (a slice of step 1; ``surfaces`` then has
        their rows only)."""
        first, stop = (0, self.n_aircraft) if rows is None else rows.indices(self.n_aircraft)[:2]
        cmd = np.where(np.isfinite(surfaces), surfaces, 0.0).tolist()
        values: list[float] = []
        take = values.extend
        for (aileron, elevator, rudder, throttle, run), (a, e, r, t), getters in zip(
            self._ops[first:stop], cmd, self._getters[first:stop], strict=True
        ):
            aileron(a)
            elevator(e)
            rudder(r)
            throttle(t)
            run()
            take(map(operator.call, getters))
        return self._state_of(values, first, stop)

    def _state_of(self, values: list[float], first: int, stop: int) -> FdmState:
        """The FdmState of aircraft ``first .. stop - 1`` from their properties read in
        :data:`_READ` order, aircraft by aircraft (frozen ones as frozen)."""
        out = np.array(values, dtype=np.float64).reshape(stop - first, len(_READ))
        out *= self._scale
        for i, row in self._frozen.items():
            if first <= i < stop:
                out[i - first] = row
        return FdmState(*out.T.copy())

    def freeze(self, index: int, row: FloatArray) -> None:
        """Stop aircraft ``index`` (a crash): its FDM no longer runs and :meth:`read` reports
        ``row`` (fields as :data:`FIELDS`, SI) for it from now on."""
        self._frozen[index] = np.asarray(row, dtype=np.float64).copy()
        self._ops[index] = (_ignore, _ignore, _ignore, _ignore, _no_run)

    @property
    def frozen(self) -> frozenset[int]:
        """Indices of the aircraft that were frozen."""
        return frozenset(self._frozen)

    def read(self, rows: slice | None = None) -> FdmState:
        """Current state of every FDM (``rows``: of those aircraft, a slice of step 1), SI
        units."""
        if rows is not None:
            first, stop = rows.indices(self.n_aircraft)[:2]
            vals = [get() for getters in self._getters[first:stop] for get in getters]
            return self._state_of(vals, first, stop)
        cols = np.array([get() for get in self._getters_flat], dtype=np.float64).reshape(
            len(_READ), len(self._getters)
        )
        cols *= self._scale_col
        for i, row in self._frozen.items():
            cols[:, i] = row
        return FdmState(*cols)

    def rows(self, rows: slice) -> BankRows:
        """Aircraft ``rows`` (a slice of step 1) of this bank, stepped, read and frozen as a
        bank of their own."""
        return BankRows(self, rows)

    def sim_time_s(self) -> float:
        """Simulated time of the first FDM, s (all run in lock-step)."""
        return float(self._execs[0].get_sim_time()) if self._execs else 0.0


class BankRows:
    """Aircraft ``rows`` of an :class:`FdmBank` (a slice of step 1), as :class:`FlightSim`
    steps a block of its aircraft: indices are the block's own."""

    def __init__(self, bank: FdmBank, rows: slice) -> None:
        self._bank = bank
        self._rows = rows
        self._first, stop = rows.indices(bank.n_aircraft)[:2]
        self.n_aircraft = stop - self._first
        self.execs = bank.execs[rows]

    def step_read(self, surfaces: FloatArray) -> FdmState:
        """:meth:`FdmBank.step_read` of these aircraft."""
        return self._bank.step_read(surfaces, self._rows)

    def read(self) -> FdmState:
        """:meth:`FdmBank.read` of these aircraft."""
        return self._bank.read(self._rows)

    def freeze(self, index: int, row: FloatArray) -> None:
        """:meth:`FdmBank.freeze` of the block's aircraft ``index``."""
        self._bank.freeze(self._first + index, row)
