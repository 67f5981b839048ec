"""mavplan: terrain-safe MAVLink missions for fixed-wing autopilots.

The library reads top-down in this order:

* :mod:`mavplan.geodesy`, :mod:`mavplan.dem` and :mod:`mavplan.terrain`: the space (local
  frame, DEM tiles with their heights in metres, terrain grid);
* :mod:`mavplan.zones` and :mod:`mavplan.problem`: the problem (start, goal, danger zones);
* :mod:`mavplan.cost`: the objective (the paper's eqs. 3-11);
* :mod:`mavplan.optimisers`: the planners (mutation-PSO of eqs. 12-14, ...);
* :mod:`mavplan.mission`: mission items and their one validation;
* :mod:`mavplan.flight`, :mod:`mavplan.flown` and :mod:`mavplan.flightpath`: what ArduPlane
  flies for a mission, the flown path's one value (built from a planned path or a resolved
  mission) and its one compiled geometry;
* :mod:`mavplan.check`: the safety check of any mission, on that geometry (the cost's
  penalties use the same one, so the plan and the check cannot disagree);
* :mod:`mavplan.formats` and :mod:`mavplan.link`: mission files and the MAVLink link;
* :mod:`mavplan.planner`: :func:`plan_mission`, which ties them together;
* :mod:`mavplan.scenario` and :mod:`mavplan.cli`: scenario files and the command line.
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
    "PlanSettings": "planner",
    "plan_mission": "planner",
}
__all__ = [*_EXPORTS, "__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'mavplan' has no attribute {name!r}")
