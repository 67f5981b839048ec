"""mavplan: terrain-safe MAVLink missions for fixed-wing autopilots.

The library reads top-down in this order:

* :mod:`mavplan.geodesy`, :mod:`mavplan.dem`, :mod:`mavplan.terrain` and
  :mod:`mavplan.terrain_io`: the space (local frame, DEM tiles opened once as a mosaic with
  their heights in metres, the terrain grid and how it is read from them);
* :mod:`mavplan.zones` and :mod:`mavplan.problem`: the problem (start, goal, danger zones);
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
  says what would make RTL's way home pass;
* :mod:`mavplan.formats` and :mod:`mavplan.link`: mission files and the MAVLink link;
* :mod:`mavplan.solve`: the one run (seed, optimise, judge the path as written), which
  ``plan``, ``experiment`` and ``batch`` make;
* :mod:`mavplan.request` and :mod:`mavplan.planner`: what a plan is asked for (settings,
  which input wins), and :func:`plan_mission`, which ties everything together;
* :mod:`mavplan.scenario`, :mod:`mavplan.batch` and :mod:`mavplan.cli`: scenario files,
  batches and the command line.
"""

__version__ = "0.1.0"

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
