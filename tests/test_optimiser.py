"""The mutation-PSO on problems with a known optimum."""

from __future__ import annotations

import numpy as np
import pytest

from mavplan.optimisers import ParticleSwarm, make_optimiser
from mavplan.optimisers.pso import mutate, swarm_radius, update_position


def sphere(target):
    calls = []

    def f(x):
        calls.append(len(x))
        return ((x - target) ** 2).sum(axis=1)

    return f, calls


def test_finds_the_minimum_of_a_sphere_and_counts_evaluations():
    target = np.array([0.3, 0.7, 0.5, 0.2])
    f, calls = sphere(target)
    opt = ParticleSwarm(swarm_size=30, iterations=200)
    r = opt.minimise(f, 4, seed=1)
    assert r.best_cost < 1e-6
    assert np.allclose(r.best_x, target, atol=1e-3)
    assert r.evaluations == sum(calls) == 30 * (r.iterations + 1)
    assert r.history[0] > r.best_cost  # it improved on the initial swarm
    assert np.all(np.diff(r.history) <= 0)  # the best never gets worse
    assert len(r.history) == r.iterations + 1


def test_stops_when_the_swarm_has_converged():
    # Without mutation the swarm collapses onto the optimum; eq. 14's 1/t kicks keep a
    # mutating swarm's radius near 0.05 / t, so it meets step 5 (ii) only after ~10^4 steps.
    f, _ = sphere(np.full(3, 0.5))
    r = ParticleSwarm(swarm_size=20, iterations=5000, mutation=False).minimise(f, 3, seed=0)
    assert r.stopped == "converged" and r.iterations < 1000
    r = ParticleSwarm(swarm_size=20, iterations=300).minimise(f, 3, seed=0)
    assert r.stopped == "iterations" and r.iterations == 300


def test_same_seed_same_result_other_seed_other_path():
    f, _ = sphere(np.array([0.1, 0.9]))
    a = ParticleSwarm(iterations=20).minimise(f, 2, seed=5)
    b = ParticleSwarm(iterations=20).minimise(f, 2, seed=5)
    c = ParticleSwarm(iterations=20).minimise(f, 2, seed=6)
    assert np.array_equal(a.best_x, b.best_x) and np.array_equal(a.history, b.history)
    assert not np.array_equal(a.history, c.history)


def test_mutation_shrinks_with_the_iteration_and_stays_in_the_cube():
    rng = np.random.default_rng(0)
    x = np.full((2000, 3), 0.5)
    early = np.abs(mutate(x, 1, 0.1, rng) - x).mean()
    late = np.abs(mutate(x, 100, 0.1, rng) - x).mean()
    # |x * N(0, 0.1) / t| has mean 0.5 * 0.1 * sqrt(2 / pi) / t
    assert abs(early - 0.05 * np.sqrt(2 / np.pi)) < 0.003
    assert abs(late - 0.05 * np.sqrt(2 / np.pi) / 100) < 0.00003
    wild = mutate(np.full((100, 3), 0.99), 1, 5.0, rng)
    assert wild.min() >= 0.0 and wild.max() <= 1.0


def test_position_update_stops_particles_on_the_faces():
    x, v = update_position(np.array([[0.9, 0.1]]), np.array([[0.3, -0.05]]))
    assert np.allclose(x, [[1.0, 0.05]]) and np.allclose(v, [[0.0, -0.05]])
    assert swarm_radius(np.array([[0.0, 0.0], [2.0, 0.0]])) == 1.0


def test_pso_is_mpso_without_mutation():
    assert make_optimiser("pso", 10, 100).mutation is False and make_optimiser("mpso", 10, 100).mutation is True


ALL = ("mpso", "apso", "pso", "ga", "de")


def ridge_problem():
    """Flat 100 m terrain with a 300 m ridge across it, start and goal on either side at 200 m."""
    from mavplan.cost import PathCost

    from .conftest import flat_terrain, make_problem

    t = flat_terrain(rows=40, cols=60)
    t.heights_m[:, 28:32] = 300.0
    p = make_problem(
        t,
        (55, -205, 200),
        (545, -205, 200),
        zones=[(300, -100, 80)],
        clearance_m=20,
        z_min_m=99,
        z_max_m=400,
        n_waypoints=3,
    )
    # the paper's cost: a 300 m ridge in 600 m is no climb for a plane
    return p, PathCost(p, corridor=False, flyable=False)


@pytest.mark.parametrize("name", ALL)
def test_every_optimiser_improves_on_its_start_within_its_budget(name):
    p, cost = ridge_problem()
    calls = []

    def counted(x):
        calls.append(len(x))
        return cost(x)

    budget = 1500
    r = make_optimiser(name, 30, budget, dim=p.dim).minimise(counted, p.dim, seed=2)
    assert sum(calls) == r.evaluations <= budget
    assert r.evaluations > budget - 2 * 30 * 2  # and uses nearly all of it
    assert r.best_cost < r.history[0]  # better than the best of the initial population
    assert cost.terms(p.decode(r.best_x[None])).feasible[0]  # found a path over the ridge (and clear of the zone)
    assert len(r.history) == len(r.history_evaluations) and r.history_evaluations[-1] == r.evaluations
    assert r.best_cost == pytest.approx(cost(r.best_x[None])[0])


@pytest.mark.parametrize("name", ALL)
def test_every_optimiser_is_reproducible(name):
    p, cost = ridge_problem()
    runs = [make_optimiser(name, 20, 400, dim=p.dim).minimise(cost, p.dim, seed=s) for s in (3, 3, 4)]
    assert np.array_equal(runs[0].best_x, runs[1].best_x)
    assert np.array_equal(runs[0].history, runs[1].history)
    assert not np.array_equal(runs[0].history, runs[2].history)


def test_apso_schedule_runs_from_start_to_end_values():
    from mavplan.optimisers.pso import tvac_coefficients

    assert tvac_coefficients(0, 100) == pytest.approx((0.9, 2.5, 0.5))
    assert tvac_coefficients(50, 100) == pytest.approx((0.65, 1.5, 1.5))
    assert tvac_coefficients(100, 100) == pytest.approx((0.4, 0.5, 2.5))
