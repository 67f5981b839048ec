"""One JSBSim aircraft in its atmosphere: the flight dynamics under mavplan's simulated autopilot.

:class:`Airframe` wraps a ``jsbsim.FGFDMExec``: it loads the shipped UAV (:data:`DEFAULT_AIRCRAFT`,
described in its XML's comment block) or any JSBSim aircraft file (``--aircraft FILE.xml``),
launches it airborne and trimmed (:meth:`Airframe.start`), sets the wind, the ISA deviation and
MIL-F-8785C turbulence (:mod:`~mavplan.sim.turbulence`), keeps JSBSim's terrain at the caller's
ground height, and advances one fixed time step per :meth:`Airframe.step`. Sans-IO: it never
sleeps; the caller owns time.

JSBSim works in feet, slugs and Rankine; everything here is SI and converted at the property
boundary. Its console output is silenced: the CLI prints JSON on stdout.

The trim (:meth:`Airframe.trim`) is this module's own, not JSBSim's ``do_trim``: JSBSim's trim
settles the engines with 0.5 s time steps, which diverges for a small propeller's inertia (the
rpm explodes and the trim fails), so here the propeller is settled by short flights from the same
initial condition and a Newton iteration zeroes the body accelerations.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import jsbsim

from ..errors import InputError
from .state import AircraftState, Controls
from .turbulence import Dryden

#: the shipped aircraft: a 2.6 m, 8.5 kg electric UAV cruising at 22 m/s EAS
DEFAULT_AIRCRAFT: Path = Path(__file__).resolve().parent / "aircraft" / "mavplan_uav" / "mavplan_uav.xml"

FT_M = 0.3048
RANKINE_PER_K = 1.8
#: ISA sea-level density, slug/ft^3 (1.225 kg/m^3)
RHO0_SLUG_FT3 = 1.225 / 515.378818


#: what :meth:`Airframe.state` reads, in AircraftState's order (JSBSim's units)
_STATE_PROPERTIES = (
    "position/lat-geod-deg", "position/long-gc-deg", "position/h-sl-meters",
    "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
    "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
    "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
    "velocities/ve-fps", "velocities/vtrue-fps", "fcs/throttle-pos-norm",
)  # fmt: skip

# silence the banner and the loading messages of every FGFDMExec made from now on
jsbsim.FGJSBBase().debug_lvl = 0


@dataclass(frozen=True)
class Trim:
    """A steady, wings-level flight: the controls that hold it and the attitude it flies at."""

    alt_m: float
    eas_mps: float
    tas_mps: float
    #: flight-path angle (0: level)
    gamma_rad: float
    alpha_rad: float
    pitch_rad: float
    #: normalised as :class:`~mavplan.sim.state.Controls` (positive elevator: nose down)
    elevator: float
    throttle: float
    #: the Newton iteration met its tolerance (body accelerations below 0.01 m/s^2, 0.005 rad/s^2)
    converged: bool

    @property
    def controls(self) -> Controls:
        return Controls(aileron=0.0, elevator=self.elevator, rudder=0.0, throttle=self.throttle)


@contextlib.contextmanager
def _captured_output() -> Iterator[list[str]]:
    """Catch what JSBSim prints; yields a list that receives the text.

    JSBSim's Python module sends C++'s ``cout`` to Python's ``sys.stdout``, and some messages
    go straight to file descriptors 1 and 2: both are caught."""
    out: list[str] = []
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    py_sink = io.StringIO()
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        try:
            with contextlib.redirect_stdout(py_sink), contextlib.redirect_stderr(py_sink):
                yield out
        finally:
            _flush_c_stdio()  # what went through C's buffered stdout: into the sink
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            sink.seek(0)
            out.append(py_sink.getvalue() + sink.read().decode("utf-8", "replace"))


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to reach (Windows): the messages may show
        pass


def _first_message(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[0][:160] if lines else "JSBSim gave no reason"


class Airframe:
    """One JSBSim aircraft in its atmosphere. Not thread-safe; one per process/flight.

    ``aircraft`` is a JSBSim aircraft XML (None: :data:`DEFAULT_AIRCRAFT`). A user's file is loaded
    with JSBSim's own data as the root, so that engines and systems it names from JSBSim's
    library are found (its folder's ``Engines/`` first). A file JSBSim cannot load, or that has no
    engine, or whose aileron or elevator moves nothing, is refused with an :class:`InputError`.
    """

    def __init__(self, aircraft: str | Path | None = None, *, dt_s: float = 1 / 100) -> None:
        if not (isinstance(dt_s, (int, float)) and 1e-4 <= dt_s <= 0.1):
            raise InputError(f"the simulation's time step must be from 0.0001 to 0.1 s, got {dt_s!r}")
        self.dt_s = float(dt_s)
        path = Path(aircraft if aircraft is not None else DEFAULT_AIRCRAFT).expanduser().resolve()
        user = path != DEFAULT_AIRCRAFT
        self.aircraft = path
        if path.suffix.lower() != ".xml" or not path.is_file():
            raise InputError(f"--aircraft: {path} is not a JSBSim aircraft file (an existing .xml)")
        root = jsbsim.get_default_root_dir() if user else str(DEFAULT_AIRCRAFT.parent.parent.parent)
        with _captured_output() as log:
            fdm = jsbsim.FGFDMExec(root)
            fdm.set_debug_level(0)
            fdm.set_aircraft_path(str(path.parent))
            try:
                loaded = fdm.load_model(path.stem, False)
            except Exception as exc:  # JSBSim raises BaseException subclasses for malformed XML
                loaded, log_exc = False, str(exc)
            else:
                log_exc = ""
        if not loaded:
            raise InputError(f"--aircraft: JSBSim cannot load {path.name}: {log_exc or _first_message(log[0])}")
        self._fdm = fdm
        if fdm.get_propulsion().get_num_engines() < 1:
            raise InputError(f"--aircraft: {path.name} has no engine (the autopilot needs a throttle)")
        fdm.set_dt(self.dt_s)
        fdm["propulsion/set-running"] = -1
        # property nodes: a third of the cost of a lookup by name, on the per-step path
        pm = fdm.get_property_manager()
        self._set_cmd = tuple(pm.get_node(f"fcs/{n}-cmd-norm").set_double_value
                              for n in ("aileron", "elevator", "rudder", "throttle"))  # fmt: skip
        self._get = tuple(pm.get_node(n).get_double_value for n in _STATE_PROPERTIES)
        self._set_gust = tuple(pm.get_node(f"atmosphere/gust-{n}-fps").set_double_value
                               for n in ("north", "east", "down"))  # fmt: skip
        self._turbulence: Dryden | None = None
        self._wind_ned_mps = (0.0, 0.0)
        self._isa_dev_k = 0.0
        self._ground_m = 0.0
        self._steps = 0
        #: the last trim flown (by :meth:`trim`, or the launch's by :meth:`start`)
        self.trimmed: Trim | None = None
        self._seed: Trim | None = None  # the last converged trim: the next one starts from it
        if user:
            self._check_controls(path.name)

    # -- setup --------------------------------------------------------------------------------

    def _check_controls(self, name: str) -> None:
        """Refuse an aircraft whose aileron or elevator command moves no aerodynamic moment."""
        fdm = self._fdm
        for cmd, moment in (("fcs/aileron-cmd-norm", "moments/l-aero-lbsft"),
                            ("fcs/elevator-cmd-norm", "moments/m-aero-lbsft")):  # fmt: skip
            seen = []
            for value in (-0.5, 0.5):
                self._set_ic(1000.0, 30.0, 0.03, 0.03, 0.0)
                fdm[cmd] = value
                for _ in range(int(0.5 / self.dt_s)):  # let the actuators follow, from the same state
                    self._run_ic()
                    fdm.run()
                self._run_ic()
                seen.append(fdm[moment])
            fdm[cmd] = 0.0
            if abs(seen[1] - seen[0]) < 1e-6 * max(1.0, abs(seen[0])):
                surface = cmd.split("/")[1].split("-")[0]
                raise InputError(f"--aircraft: {name}'s {surface} ({cmd}) moves no control surface")

    def _run_ic(self) -> None:
        self._fdm.run_ic()
        # run_ic copies the IC's wind over the atmosphere's: put the steady wind back
        self._fdm["atmosphere/wind-north-fps"] = self._wind_ned_mps[0] / FT_M
        self._fdm["atmosphere/wind-east-fps"] = self._wind_ned_mps[1] / FT_M
        self._fdm["atmosphere/wind-down-fps"] = 0.0

    def _sigma_at(self, alt_m: float) -> float:
        fdm = self._fdm
        fdm["ic/h-sl-ft"] = alt_m / FT_M
        fdm["atmosphere/delta-T"] = self._isa_dev_k * RANKINE_PER_K
        self._run_ic()
        # EAS is of ISA's sea-level density; JSBSim's sigma is of the (ISA-deviated) air's
        return fdm["atmosphere/rho-slugs_ft3"] / RHO0_SLUG_FT3

    def _set_ic(self, alt_m: float, tas_mps: float, alpha_rad: float, pitch_rad: float, heading_rad: float,
                lat_deg: float | None = None, lon_deg: float | None = None) -> None:  # fmt: skip
        """Set JSBSim's initial condition: wings level, no sideslip, the air's velocity from the
        airspeed and the flight-path angle (pitch - alpha), plus the wind, over the ground."""
        fdm = self._fdm
        if lat_deg is not None:
            fdm["ic/lat-geod-deg"] = lat_deg
            fdm["ic/long-gc-deg"] = lon_deg
        fdm["ic/h-sl-ft"] = alt_m / FT_M
        fdm["ic/terrain-elevation-ft"] = self._ground_m / FT_M
        fdm["atmosphere/delta-T"] = self._isa_dev_k * RANKINE_PER_K
        wn, we = self._wind_ned_mps
        speed = math.hypot(wn, we)
        fdm["ic/vw-mag-fps"] = speed / FT_M
        # the IC's wind direction is the way the air moves (checked against the atmosphere's)
        fdm["ic/vw-dir-deg"] = math.degrees(math.atan2(we, wn)) % 360.0 if speed > 0 else 0.0
        fdm["ic/phi-rad"] = 0.0
        fdm["ic/theta-rad"] = pitch_rad
        fdm["ic/psi-true-rad"] = heading_rad
        gamma = pitch_rad - alpha_rad
        horizontal = tas_mps * math.cos(gamma)
        fdm["ic/vn-fps"] = (horizontal * math.cos(heading_rad) + wn) / FT_M
        fdm["ic/ve-fps"] = (horizontal * math.sin(heading_rad) + we) / FT_M
        fdm["ic/vd-fps"] = -tas_mps * math.sin(gamma) / FT_M
        fdm["ic/p-rad_sec"] = 0.0
        fdm["ic/q-rad_sec"] = 0.0
        fdm["ic/r-rad_sec"] = 0.0

    def _set_controls(self, c: Controls) -> None:
        fdm = self._fdm
        fdm["fcs/aileron-cmd-norm"] = c.aileron
        fdm["fcs/elevator-cmd-norm"] = c.elevator
        fdm["fcs/rudder-cmd-norm"] = c.rudder
        fdm["fcs/throttle-cmd-norm"] = c.throttle

    # -- the trim -----------------------------------------------------------------------------

    def _accelerations(self, ic: tuple, elevator: float, throttle: float) -> tuple[float, float, float]:
        """Body accelerations (u, w in m/s^2, q in rad/s^2) at the initial condition ``ic`` with
        these controls, once the propeller and the servos have settled on them."""
        fdm = self._fdm
        fdm["fcs/aileron-cmd-norm"] = 0.0
        fdm["fcs/rudder-cmd-norm"] = 0.0
        fdm["fcs/elevator-cmd-norm"] = elevator
        last, still = (-1.0, math.inf), 0
        for loop in range(500):
            self._set_ic(*ic)
            self._run_ic()
            now = self._rpm(), self._elevator_pos()
            # from a standing propeller, a little power first: JSBSim spins it up with torque / 1 rad/s
            applied = throttle if now[0] > 300.0 else min(throttle, 0.02)
            fdm["fcs/throttle-cmd-norm"] = applied
            steady = abs(now[0] - last[0]) <= 2e-4 * max(now[0], 100.0) and abs(now[1] - last[1]) < 1e-5
            still = still + 1 if steady and applied == throttle else 0
            # settled: still for a few loops in a row (an engine's or a servo's lag starts slowly)
            if still >= 3 and loop >= 8:
                break
            last = now
            for _ in range(4):
                fdm.run()
        return (
            fdm["accelerations/udot-ft_sec2"] * FT_M,
            fdm["accelerations/wdot-ft_sec2"] * FT_M,
            fdm["accelerations/qdot-rad_sec2"],
        )

    def _rpm(self) -> float:
        fdm = self._fdm
        try:
            return fdm["propulsion/engine/propeller-rpm"]
        except KeyError:  # a jet or a rocket: nothing to settle but its spool
            return fdm["propulsion/engine/thrust-lbs"]

    def _elevator_pos(self) -> float:
        return self._fdm["fcs/elevator-pos-norm"]

    def trim(self, alt_m: float, eas_mps: float, *, gamma_rad: float = 0.0, heading_deg: float = 0.0,
             lat_deg: float | None = None, lon_deg: float | None = None) -> Trim:  # fmt: skip
        """The controls and the angle of attack of a steady, wings-level flight at ``eas_mps``
        (equivalent airspeed) and ``alt_m`` AMSL, climbing at ``gamma_rad`` (0: level), in the
        current ISA deviation; the airframe is left in that flight, its propeller settled.

        A Newton iteration on (alpha, elevator, throttle) zeroes the body accelerations (u, w, q)
        that JSBSim computes at the initial condition; the throttle's effect is measured after
        the propeller has settled by short flights from the same state. ``converged`` is False
        where no steady flight exists (below the stall speed, or beyond the motor's power).
        """
        fdm = self._fdm
        tas = eas_mps / math.sqrt(self._sigma_at(alt_m))
        heading = math.radians(heading_deg)
        if lat_deg is None:
            lat_deg, lon_deg = fdm["ic/lat-geod-deg"], fdm["ic/long-gc-deg"]
        seed = self._seed
        x = [math.radians(3.0), 0.0, 0.4] if seed is None else [seed.alpha_rad, seed.elevator, seed.throttle]
        steps = (math.radians(0.25), 0.02, 0.02)
        most = (math.radians(3.0), 0.25, 0.25)
        lows, highs = (math.radians(-10.0), -1.0, 0.0), (math.radians(30.0), 1.0, 1.0)

        def residual(v):
            ic = (alt_m, tas, v[0], v[0] + gamma_rad, heading, lat_deg, lon_deg)
            return self._accelerations(ic, v[1], v[2])

        # the trim is of the air alone: no ground under the skids, no turbulence
        gusts = [fdm[f"atmosphere/gust-{n}-fps"] for n in ("north", "east", "down")]
        saved = self._ground_m
        self._ground_m = alt_m - 10_000.0
        for put in self._set_gust:
            put(0.0)
        try:
            x, converged = self._newton(residual, x, steps, most, lows, highs)
        finally:
            self._ground_m = saved
            for put, v in zip(self._set_gust, gusts):
                put(v)
            fdm["position/terrain-elevation-asl-ft"] = saved / FT_M
        trim = Trim(alt_m=alt_m, eas_mps=eas_mps, tas_mps=tas, gamma_rad=gamma_rad, alpha_rad=x[0],
                    pitch_rad=x[0] + gamma_rad, elevator=x[1], throttle=x[2], converged=converged)  # fmt: skip
        if converged:
            self._seed = trim
        self.trimmed = trim
        return trim

    @staticmethod
    def _newton(residual, x, steps, most, lows, highs) -> tuple[list[float], bool]:
        converged = False
        r = residual(x)
        for _ in range(20):
            if abs(r[0]) < 0.01 and abs(r[1]) < 0.01 and abs(r[2]) < 0.005:
                converged = True
                break
            jac = []
            for k in range(3):
                xp = list(x)
                # perturb inwards at a bound, so that the column is measured
                xp[k] += steps[k] if x[k] + steps[k] <= highs[k] else -steps[k]
                rp = residual(xp)
                jac.append([(rp[i] - r[i]) / (xp[k] - x[k]) for i in range(3)])
            dx = _solve3([[jac[k][i] for k in range(3)] for i in range(3)], [-v for v in r])
            if dx is None:
                break
            # damp the step to the region where the linearisation holds
            scale = min(1.0, *(most[k] / max(abs(dx[k]), 1e-12) for k in range(3)))
            x = [min(max(x[k] + scale * dx[k], lows[k]), highs[k]) for k in range(3)]
            r = residual(x)
        return x, converged

    # -- the flight ---------------------------------------------------------------------------

    def start(self, lat_deg: float, lon_deg: float, alt_m: float, heading_deg: float, eas_mps: float, *,
              ground_m: float, isa_dev_k: float = 0.0) -> AircraftState:  # fmt: skip
        """Launch: airborne at ``alt_m`` AMSL over ground at ``ground_m``, wings level on
        ``heading_deg`` at ``eas_mps`` equivalent airspeed, motor running, trimmed for level flight
        in the air (as a catapult or a hand launch leaves it). The wind set before is the launch's:
        the airspeed is made good in it. Time restarts at 0."""
        for name, v in (("latitude", lat_deg), ("longitude", lon_deg), ("altitude", alt_m), ("heading", heading_deg),
                        ("airspeed", eas_mps), ("ground height", ground_m), ("ISA deviation", isa_dev_k)):  # fmt: skip
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"the launch's {name} must be a finite number, got {v!r}")
        if eas_mps <= 0:
            raise InputError(f"the launch's airspeed must be positive, got {eas_mps!r}")
        self._isa_dev_k = float(isa_dev_k)
        self._ground_m = float(ground_m)
        trim = self.trim(alt_m, eas_mps, heading_deg=heading_deg, lat_deg=lat_deg, lon_deg=lon_deg)
        if not trim.converged:  # e.g. a user's aircraft below its stall speed: launch it as it comes
            trim = Trim(alt_m, eas_mps, trim.tas_mps, 0.0, math.radians(2.0), math.radians(2.0), 0.0, 0.5, False)
            self.trimmed = trim
        self._set_ic(alt_m, trim.tas_mps, trim.alpha_rad, trim.pitch_rad, math.radians(heading_deg), lat_deg, lon_deg)
        self._set_controls(trim.controls)
        self._run_ic()
        self._steps = 0
        return self.state()

    def set_wind(self, speed_mps: float, from_deg: float) -> None:
        """A steady, horizontal wind of ``speed_mps`` blowing FROM ``from_deg`` (true): from 270,
        the air moves east. JSBSim's wind properties are the air's velocity, towards."""
        if not (math.isfinite(speed_mps) and speed_mps >= 0 and math.isfinite(from_deg)):
            raise InputError(f"a wind must be a speed >= 0 and a direction, got {speed_mps!r}@{from_deg!r}")
        to = math.radians(from_deg + 180.0)
        self._wind_ned_mps = (speed_mps * math.cos(to), speed_mps * math.sin(to))
        self._fdm["atmosphere/wind-north-fps"] = self._wind_ned_mps[0] / FT_M
        self._fdm["atmosphere/wind-east-fps"] = self._wind_ned_mps[1] / FT_M
        self._fdm["atmosphere/wind-down-fps"] = 0.0

    def set_turbulence(self, severity: str | None, seed: int) -> None:
        """MIL-F-8785C turbulence at the height above the ground (:class:`~mavplan.sim.turbulence.Dryden`,
        JSBSim's gust), reproducible from ``seed``; after :meth:`set_wind`, whose direction its axes follow.

        ``'light'``, ``'moderate'`` and ``'severe'`` are the spec's levels: probability of
        exceedance 10^-2, 10^-3 and 10^-5 above 2,000 ft AGL, and a wind at 20 ft of 15, 30 and
        45 kt below 1,000 ft AGL (blended between); None: calm.
        """
        self._fdm["atmosphere/turb-type"] = 0  # JSBSim's own takes the height above sea level: ours, the ground's
        if severity is None:
            self._turbulence = None
            return
        level = str(severity).lower()
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
            raise InputError(f"--seed must be an integer from 0 to 2^31-1, got {seed!r}")
        self._turbulence = Dryden(level, seed, self.dt_s, self._wind_from_deg())

    def _wind_from_deg(self) -> float:
        n, e = self._wind_ned_mps
        return math.degrees(math.atan2(-e, -n)) % 360.0 if (n or e) else 0.0

    def set_ground_m(self, ground_m: float) -> None:
        """The terrain's height AMSL under the aircraft (its skids touch it; turbulence scales with it)."""
        self._ground_m = ground_m
        self._fdm["position/terrain-elevation-asl-ft"] = ground_m / FT_M

    def step(self, controls: Controls) -> AircraftState:
        """Advance ``dt_s`` with these controls; the state at the end of the step."""
        ail, elev, rud, thr = self._set_cmd
        ail(controls.aileron)
        elev(controls.elevator)
        rud(controls.rudder)
        thr(controls.throttle)
        if self._turbulence is not None:
            h, tas = self._get[2](), self._get[13]() * FT_M
            for put, v in zip(self._set_gust, self._turbulence.step(h - self._ground_m, tas)):
                put(v / FT_M)
        self._fdm.run()
        self._steps += 1
        return self.state()

    def state(self) -> AircraftState:
        lat, lon, h, vn, ve, vd, phi, theta, psi, p, q, r, eas, tas, thr = (g() for g in self._get)
        return AircraftState(self._steps * self.dt_s, lat, lon, h, vn * FT_M, ve * FT_M, vd * FT_M, phi, theta, psi,
                             p, q, r, eas * FT_M, tas * FT_M, thr)  # fmt: skip

    # -- what else the simulator reads ----------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self._steps * self.dt_s

    @property
    def on_ground(self) -> bool:
        """A skid, wheel or structure point touches the terrain."""
        return abs(self._fdm["forces/fbz-gear-lbs"]) > 0.0

    @property
    def alpha_rad(self) -> float:
        return self._fdm["aero/alpha-rad"]

    @property
    def beta_rad(self) -> float:
        return self._fdm["aero/beta-rad"]

    @property
    def mass_kg(self) -> float:
        return self._fdm["inertia/weight-lbs"] * 0.45359237

    @property
    def wing_area_m2(self) -> float:
        return self._fdm["metrics/Sw-sqft"] * FT_M**2

    def property(self, name: str) -> float:
        """Any JSBSim property (raw units), for diagnostics and tests."""
        return self._fdm[name]


def _solve3(a: list[list[float]], b: list[float]) -> list[float] | None:
    """Solve a 3x3 linear system by Cramer's rule; None when it is singular."""

    def det(m):
        return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))  # fmt: skip

    d = det(a)
    if abs(d) < 1e-15:
        return None
    out = []
    for k in range(3):
        m = [row[:] for row in a]
        for i in range(3):
            m[i][k] = b[i]
        out.append(det(m) / d)
    return out
