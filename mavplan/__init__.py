"""mavplan: terrain-safe MAVLink missions for fixed-wing autopilots.

The library reads top-down in this order:

* :mod:`mavplan.geodesy` and :mod:`mavplan.terrain`: the space (local frame, terrain grid);
* :mod:`mavplan.zones` and :mod:`mavplan.problem`: the problem (start, goal, danger zones);
* :mod:`mavplan.cost`: the objective (the paper's eqs. 3-11);
* :mod:`mavplan.optimisers`: the planners (mutation-PSO of eqs. 12-14, ...);
* :mod:`mavplan.check`: an independent safety check of a path;
* :mod:`mavplan.mission` and :mod:`mavplan.formats`: mission items and files;
* :mod:`mavplan.planner`: :func:`plan_mission`, which ties them together;
* :mod:`mavplan.scenario` and :mod:`mavplan.cli`: scenario files and the command line.
"""

__version__ = "0.1.0"

from .errors import InfeasiblePlanError, InputError, MavplanError  # noqa: E402
from .planner import Plan, PlanSettings, plan_mission  # noqa: E402
from .problem import GeoPoint  # noqa: E402
from .zones import DangerZone  # noqa: E402

__all__ = [
    "DangerZone",
    "GeoPoint",
    "InfeasiblePlanError",
    "InputError",
    "MavplanError",
    "Plan",
    "PlanSettings",
    "__version__",
    "plan_mission",
]
