"""One wiring: every optimisation (``plan``, ``experiment``, batches) is made by :func:`run_once`.

:func:`prepare` sets a problem up for the settings: the grid search's seed (the problem
rebuilt around it, with its waypoint count), the objective the optimiser minimises, the
judge (the same cost, exactly as ``check`` judges), the optimiser, its first population and
the safe fallback. :func:`run_once` makes one run: solve, take the best path as its mission
carries it (1e-7 degree, centimetres up), lift it where it falls short (:func:`repair`) and
judge that path, the one a mission would carry. :class:`Termination` says when the planner
stops making runs. Everything is pure: the same arguments give the same result, in any process.

:func:`seed_population` turns a seed path into the initial positions (the seed itself, then
copies of it moved a little); :func:`traced` makes the objective from a cost and records its
:class:`Trace`: the best cost after each batch and whether that path is feasible.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .cost import PathCost
from .errors import InputError
from .flightpath import GRADIENT, GRADIENT_LIMIT, RUN, SHORTFALL, clearance_ok
from .optimisers import Optimiser, OptimiseResult, make_optimiser
from .problem import Problem
from .seed import Seed, find_seed

if TYPE_CHECKING:
    from .request import PlanSettings

#: a swarm started from the closest-fit seed stops after this many iterations without a better path
#: (it can rarely better that seed: on the shipped scenarios and routes it never did, neither in
#: the default 150 iterations nor in 20,000 evaluations; each stalled iteration costs 0.01-0.05 s)
PATIENCE = 5

#: copies of the seed put into the first population, and how far they are moved (unit cube)
SEED_COPIES = 9
SEED_SPREAD = 0.01


def seed_population(problem: Problem, waypoints_m: np.ndarray, seed: int) -> np.ndarray:
    """The seed's waypoints ``(n_waypoints, 3)`` encoded, then :data:`SEED_COPIES` copies moved by
    a Gaussian of :data:`SEED_SPREAD` (drawn from ``seed``, apart from the optimiser's draws)."""
    x0 = problem.encode(np.asarray(waypoints_m, float)[None])[0]
    rng = np.random.default_rng([int(seed), 2])
    copies = np.clip(x0 + rng.normal(0.0, SEED_SPREAD, (SEED_COPIES, x0.size)), 0.0, 1.0)
    return np.vstack([x0, copies])


@dataclass
class Trace:
    """An optimisation as its objective saw it, one entry per batch of evaluations: the
    evaluations spent, the best cost so far, and whether that best path is feasible by the
    one rule (:attr:`~mavplan.cost.CostTerms.feasible` judged exactly as ``check`` does)."""

    evaluations: list[int] = field(default_factory=list)
    cost: list[float] = field(default_factory=list)
    feasible: list[bool] = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.array(self.evaluations, int), np.array(self.cost, float), np.array(self.feasible, bool)


def traced(
    problem: Problem,
    cost: PathCost,
    judge: PathCost,
    on_batch: Callable[[int, float, bool], None] | None = None,
) -> tuple[Callable[[np.ndarray], np.ndarray], Trace]:
    """The objective of ``cost`` over ``problem``'s unit cube, and the :class:`Trace` it fills.

    ``judge`` decides feasibility (the planner's ``cost`` asks a margin beyond ``check``, so
    its own verdict would be stricter than the rule); it is asked about a batch's best path
    only when that path is a new best. ``on_batch(evaluations, best cost, best is feasible)``
    is called after each batch. The costs returned are ``cost``'s alone, so tracing changes
    no result.
    """
    trace = Trace()

    def objective(u: np.ndarray) -> np.ndarray:
        paths = problem.decode(u)
        total = cost.terms(paths).total
        i = int(np.argmin(total))
        best, feasible = (trace.cost[-1], trace.feasible[-1]) if trace.cost else (np.inf, False)
        if total[i] < best:
            best, feasible = float(total[i]), bool(judge.terms(paths[i : i + 1]).feasible[0])
        trace.evaluations.append((trace.evaluations[-1] if trace.evaluations else 0) + len(total))
        trace.cost.append(best)
        trace.feasible.append(feasible)
        if on_batch is not None:
            on_batch(trace.evaluations[-1], best, feasible)
        return total

    return objective, trace


@dataclass(frozen=True)
class Termination:
    """When the planner stops (OMPL's termination condition): ``patience`` iterations without a
    better path end a run (0: the run spends its budget); runs are repeated, with the next
    seeds, while the best path is infeasible as written, up to ``max_runs`` runs or, without
    that, for ``time_limit_s``; an unseeded plan makes one run, as the paper's algorithms ran."""

    patience: int
    repeat: bool
    time_limit_s: float
    max_runs: int | None

    @classmethod
    def of(cls, settings: PlanSettings) -> Termination:
        s = settings
        patience = PATIENCE if s.seeded and s.waypoint_count is None and s.evaluations is None else 0
        return cls(patience, bool(s.seeded), float(s.time_limit_s), s.max_runs)

    def done(self, runs: int, elapsed_s: float, feasible: bool) -> bool:
        """Whether to stop after ``runs`` runs in ``elapsed_s``, the last one ``feasible`` as written."""
        if feasible or not self.repeat:
            return True
        return elapsed_s > self.time_limit_s if self.max_runs is None else runs >= self.max_runs


def objective_for(problem: Problem, settings: PlanSettings) -> PathCost:
    """The cost the optimiser minimises: the flown path's (default; asking :data:`~mavplan.cost.SPARE`
    beyond ``check``) or the paper's model, with or without the turn and climb terms."""
    return PathCost(problem, corridor=settings.corridor, flyable=settings.flyable, spare=settings.corridor)


def judge_for(problem: Problem, settings: PlanSettings) -> PathCost:
    """The same cost judging exactly as ``check`` does (no spare): whether a path is feasible."""
    return PathCost(problem, corridor=settings.corridor, flyable=settings.flyable)


def optimiser_for(settings: PlanSettings, dim: int, budget: int | None = None) -> Optimiser:
    """The settings' optimiser for a search space of ``dim`` with ``budget`` evaluations (default:
    the settings'), stopping as :class:`Termination` says."""
    s = settings
    try:
        return make_optimiser(
            s.algorithm, s.swarm_size, budget or s.budget, w=s.w, a1=s.a1, a2=s.a2, dim=dim,
            patience=Termination.of(s).patience,
        )  # fmt: skip
    except ValueError as exc:
        raise InputError(str(exc)) from None


@dataclass
class Setup:
    """A problem set up for planning (:func:`prepare`)."""

    #: the problem, rebuilt around the seed when there is one
    problem: Problem
    cost: PathCost
    judge: PathCost
    optimiser: Optimiser
    #: the first population's given positions (the seed and copies), or None
    init: np.ndarray | None
    #: the seed path as its mission carries it, when it is feasible as written (the plan's fallback)
    fallback: np.ndarray | None
    seed: Seed | None
    notes: list[str] = field(default_factory=list)


def prepare(problem: Problem, settings: PlanSettings, budget: int | None = None) -> Setup:
    """Set ``problem`` up for ``settings`` (``budget``: evaluations per run, default the settings').

    Seeded (the default), the grid search finds the seed and the problem is rebuilt around
    it; the seed path, as its mission carries it and lifted where it falls short of the
    objective, starts the swarm.

    Raises:
        NoPathError: the grid search proves there is no path.
    """
    s = settings
    seed, init, fallback, notes = None, None, None, []
    if s.seeded:
        seed = find_seed(problem, s.waypoint_count)
        notes = list(seed.notes)
        want = s.waypoint_count
        if want is not None and want < seed.waypoints:
            notes.append(
                f"the route needs {seed.waypoints} waypoints (its turns and terrain); {want} asked for: "
                f"planning with {seed.waypoints}"
            )
        problem, waypoints = seeded_problem(problem, seed, want)
        path = np.vstack([problem.start_m, waypoints, problem.goal_m])
        path, _ = repair(problem, problem.quantised(path), objective_for(problem, s))
        fallback = problem.quantised(path)
        init = seed_population(problem, fallback[1:-1], s.seed)
    cost, judge = objective_for(problem, s), judge_for(problem, s)
    if fallback is not None and not judge.terms(fallback[None]).feasible[0]:
        fallback = None
    return Setup(problem, cost, judge, optimiser_for(s, problem.dim, budget), init, fallback, seed, notes)


@dataclass
class RunOutcome:
    """One run: the optimiser's result, its trace, and its best path as a mission carries it."""

    result: OptimiseResult
    trace: Trace
    #: the best path, quantised as written (and lifted where it fell short), ``(M, 3)``
    path_m: np.ndarray
    #: whether that path is feasible, judged exactly as ``check`` judges its mission
    feasible: bool


def run_once(
    setup: Setup, seed: int, repair_short: bool = True, on_batch: Callable[[int, float, bool], None] | None = None
) -> RunOutcome:
    """One run from ``seed``: solve, quantise as written, lift what falls short (``repair_short``;
    a grid square the file's rounding touched), and judge the written path."""
    problem, judge = setup.problem, setup.judge
    objective, trace = traced(problem, setup.cost, judge, on_batch)
    result = setup.optimiser.minimise(objective, problem.dim, int(seed), init=setup.init)
    path_m = problem.quantised(problem.decode(result.best_x[None])[0])
    ok = bool(judge.terms(path_m[None]).feasible[0])
    if not ok and repair_short:
        path_m, ok = repair(problem, path_m, judge)
        path_m = problem.quantised(path_m)
        ok = ok and bool(judge.terms(path_m[None]).feasible[0])
    return RunOutcome(result, trace, path_m, ok)


def repair(problem: Problem, path: np.ndarray, cost, rounds: int = 40) -> tuple[np.ndarray, bool]:
    """Lift a path's waypoints where it falls short of the clearance as flown; returns it and whether it is feasible.

    Each round judges the path (``cost``: a :class:`~mavplan.cost.PathCost`) and raises the
    interior waypoints at both ends of each short leg by the shortfall (plus 0.5 m), within
    the altitude band and as far as the legs beside each stay within their gradients (what one
    end cannot take, the other does); the start and goal stay.
    """
    path = np.array(path, float)
    for _ in range(rounds):
        if cost.terms(path[None]).feasible[0]:
            return path, True
        lifted = False
        table = cost.flight_table(path)[: len(path) - 1]
        flown = _flown_runs(path, table)
        for j, row in enumerate(table):
            if clearance_ok(row[SHORTFALL]):
                continue
            want = row[SHORTFALL] + 0.5
            near = min(want, _lift_room(problem, path, table, flown, j))
            far = min(2.0 * want - near, _lift_room(problem, path, table, flown, j + 1))
            for w, up in ((j, near), (j + 1, far)):
                if up > 1e-6:
                    path[w, 2] += up
                    lifted = True
        if not lifted:
            break
    return path, bool(cost.terms(path[None]).feasible[0])


#: the share of a leg's gradient limit a lift may use (the limit falls a little as the leg rises into thinner air)
LIFT_GRADIENT_SHARE = 0.995
#: ... and where the lift turns the leg the other way (a climb's limit and a descent's differ by up to ~6 %)
FLIPPED_GRADIENT_SHARE = 0.9


def _flown_runs(path: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Each leg's flown distance as the table judged it (its gradient over it; a level leg: its run)."""
    dz = np.diff(path[:, 2])[: len(table)]
    g = table[:, GRADIENT]
    ok = (g != 0.0) & np.isfinite(g)
    return np.where(ok, dz / np.where(ok, g, 1.0), table[:, RUN])


def _lift_room(problem: Problem, path: np.ndarray, table: np.ndarray, flown: np.ndarray, w: int) -> float:
    """How far waypoint ``w`` may rise now: within the altitude band, the climb into it and the descent out of
    it within their limits (the table's; a share of it where the lift would turn a descent into a climb or a
    climb into a descent, whose limits differ by a few per cent)."""
    if not 0 < w < len(path) - 1:
        return 0.0
    room = problem.z_max_m - path[w, 2]
    for k, sign in ((w - 1, 1.0), (w, -1.0)):  # the leg into w climbs more, the leg out of it sinks more
        if flown[k] <= 0.0:
            continue
        dz = path[k + 1, 2] - path[k, 2]
        share = LIFT_GRADIENT_SHARE if sign * dz >= 0.0 else FLIPPED_GRADIENT_SHARE
        room = min(room, share * table[k, GRADIENT_LIMIT] * flown[k] - sign * dz)
    return max(room, 0.0)


def seeded_problem(problem: Problem, seed: Seed, n_waypoints: int | None = None) -> tuple[Problem, np.ndarray]:
    """The problem set up around a seed, and the seed's waypoints ``(n, 3)`` in it.

    The start and goal take the seed's altitudes (a loiter climb over home, a descent in the
    goal's loiter); waypoints are ordered along the seed's line. ``n_waypoints`` (None: the
    seed's own count) adds points on the seed's longest legs; fewer than the seed needs are
    not possible (the caller says so).
    """
    path = seed.path_m.copy()
    want = max(n_waypoints if n_waypoints is not None else seed.waypoints, seed.waypoints, 1)
    while len(path) - 2 < want:  # split the longest leg in two
        runs = np.hypot(*np.diff(path[:, :2], axis=0).T)
        j = int(np.argmax(runs))
        path = np.insert(path, j + 1, (path[j] + path[j + 1]) / 2, axis=0)
    start = np.array([*problem.start_m[:2], path[0, 2]])
    goal = np.array([*problem.goal_m[:2], path[-1, 2]])
    new = dataclasses.replace(
        problem,
        start_m=start,
        goal_m=goal,
        takeoff_alt_m=seed.takeoff_alt_m,
        goal_loiter_alt_m=seed.goal_loiter_alt_m,
        n_waypoints=len(path) - 2,
        route_m=seed.route_m,
        z_max_m=max(problem.z_max_m, float(path[:, 2].max()) + 1.0),
    )
    return new, path[1:-1]
