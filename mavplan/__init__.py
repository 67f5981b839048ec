"""mavplan: terrain-safe MAVLink missions for fixed-wing autopilots.

The library reads top-down in this order:

* :mod:`mavplan.geodesy`, :mod:`mavplan.dem`, :mod:`mavplan.terrain` and
  :mod:`mavplan.terrain_io`: the space (local frame, DEM tiles opened once as a mosaic with
  their heights in metres, the terrain grid and how it is read from them);
* :mod:`mavplan.zones` and :mod:`mavplan.problem`: the problem (start, goal, danger zones);
  :mod:`mavplan.vehicle` and :mod:`mavplan.air`: the aircraft and the air it flies in (ISA,
  true airspeed, the wind, the design climb);
* :mod:`mavplan.cost` (compiled in :mod:`mavplan.kernel`): the objective (the paper's eqs. 3-11);
* :mod:`mavplan.seed`: the grid search for a safe path, or the proof there is none;
* :mod:`mavplan.optimisers`: the planners (mutation-PSO of eqs. 12-14, ...);
* :mod:`mavplan.mission`: mission items and their one validation;
* :mod:`mavplan.flight`, :mod:`mavplan.flown` and :mod:`mavplan.flightpath`: what ArduPlane
  flies for a mission, the flown path's one value (built from a planned path or a resolved
  mission) and its one compiled geometry;
* :mod:`mavplan.check`: the safety check of any mission, on that geometry (the cost's
  penalties use the same one, so the plan and the check cannot disagree);
  :mod:`mavplan.check_dem` reads the DEM around a mission for it, :mod:`mavplan.advice`
  says what would make RTL's way home pass; :mod:`mavplan.failsafe` judges a failsafe RTL from
  every point of the route and places rally points (:mod:`mavplan.rally`) that make it safe;
* :mod:`mavplan.formats` and :mod:`mavplan.link`: mission files and the MAVLink link (with
  :mod:`mavplan.link.serve`, the vehicle's side of the mission protocol, and :mod:`mavplan.link.fly`,
  a mission flown on a vehicle and judged live);
* :mod:`mavplan.sim`: the simulator, a JSBSim aircraft under a simulated ArduPlane, whose flights
  are judged by check's rules against the DEM's own pixels (``simulate``), and served over
  MAVLink as a vehicle (``sim-vehicle``);
* :mod:`mavplan.solve`: the one run (seed, optimise, judge the path as written), which
  ``plan``, ``experiment`` and ``batch`` make;
* :mod:`mavplan.request` and :mod:`mavplan.planner`: what a plan is asked for (settings,
  which input wins), and :func:`plan_mission`, which ties everything together;
* :mod:`mavplan.scenario`, :mod:`mavplan.batch` and :mod:`mavplan.cli`: scenario files,
  batches and the command line.
"""

__version__ = "0.1.0"


def _numba_cache() -> None:
    """Keep numba's compiled cache per version of this package's source.

    numba invalidates a cached function when its own file changes, not when a function it
    calls from another module does: after an update that changes only ``flightpath.py``, the
    cost's kernel would run the old geometry from the cache while ``check`` runs the new one.
    So the cache lives in a folder named for a hash of every source file's name, size and
    modification time (cheap at every start; any change to any file gives a new folder), unless
    ``NUMBA_CACHE_DIR`` says otherwise; it is set before anything imports numba.
    """
    import os
    import zlib

    if "NUMBA_CACHE_DIR" in os.environ:
        return
    here = os.path.dirname(os.path.abspath(__file__))
    stamp = []
    for folder, dirs, files in os.walk(here):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if name.endswith(".py"):
                st = os.stat(os.path.join(folder, name))
                stamp.append(f"{os.path.relpath(os.path.join(folder, name), here)} {st.st_size} {st.st_mtime_ns}")
    key = f"{zlib.crc32(chr(10).join(stamp).encode()):08x}{len(stamp):04x}"
    root = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "mavplan")
    folder = os.path.join(root, f"numba-{key}")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError:
        return  # numba's own place (__pycache__) then
    os.environ["NUMBA_CACHE_DIR"] = folder


_numba_cache()

#: the public API, imported on first use so that ``mavplan --help`` or ``mavplan upload`` do
#: not load the terrain and optimiser stack
_EXPORTS = {
    "DangerZone": "zones",
    "GeoPoint": "problem",
    "InfeasiblePlanError": "errors",
    "InputError": "errors",
    "MavplanError": "errors",
    "Plan": "planner",
    "PlanSettings": "request",
    "plan_mission": "planner",
}
__all__ = [*_EXPORTS, "__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'mavplan' has no attribute {name!r}")
