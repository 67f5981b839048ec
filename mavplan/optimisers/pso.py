"""Particle swarms: the paper's improved PSO with adaptive mutation, and its two baselines.

One iteration is the paper's steps 2-5 as small operators: :func:`update_velocity` (eq. 12),
:func:`update_position` (eq. 13, ``dt = 1``), :func:`mutate` (eq. 14), then evaluation,
:func:`update_bests` and the termination test :func:`swarm_radius`. Three variants share it:

* ``mpso``: the paper's improved PSO, constant ``w, a1, a2`` and adaptive mutation;
* ``pso``: the standard PSO of eqs. 12-13, constant coefficients, no mutation;
* ``apso``: PSO with dynamically adjusted coefficients, the paper's reference [8]. The
  schedule implemented is the common one of that family: inertia decreasing linearly from
  0.9 to 0.4 (Shi and Eberhart, "Empirical study of particle swarm optimization", CEC 1999)
  and time-varying acceleration coefficients, ``a1`` from 2.5 to 0.5 and ``a2`` from 0.5 to
  2.5 (Ratnaweera, Halgamuge and Watson, "Self-organizing hierarchical particle swarm
  optimizer with time-varying acceleration coefficients", IEEE TEC 8(3), 2004), each
  ``c(t) = c_start + (c_end - c_start) t / T`` over the ``T`` iterations.

Choices the paper leaves open, made here:

* the search space is the unit cube ``[0, 1]^D`` (the problem maps it to metres), so
  eq. 14's multiplicative mutation and ``sigma = 10 %`` of the search space are
  dimensionless;
* every particle is mutated every iteration, each coordinate with its own Gaussian draw,
  with ``m = 1 / t`` (``t`` = 1, 2, ...);
* positions leaving the cube are put back on its face and that velocity component is set
  to zero; velocities are clamped to ``v_max`` per coordinate (standard practice, not in
  the paper);
* "radius of the swarm": the largest distance of a particle from the swarm's mean, and
  "search space size": the cube's diagonal ``sqrt(D)``. The run stops early when the
  radius falls below ``1e-3 %`` of it. With mutation the ``1/t`` kicks keep the radius
  near ``0.05/t``, so in practice the iteration limit ends a mutating run;
* ``patience`` (not in the paper; off unless asked for): a run that starts from a safe seed
  path stops once its best has not improved for that many iterations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import BatchCost, OptimiseResult, with_init


def update_velocity(v, x, pbest, gbest, w, a1, a2, v_max, rng):
    """Eq. 12 with fresh uniform draws ``u_d``, ``U_d`` per particle and coordinate."""
    u = rng.random(x.shape)
    big_u = rng.random(x.shape)
    v = w * v + a1 * u * (pbest - x) + a2 * big_u * (gbest - x)
    return np.clip(v, -v_max, v_max)


def update_position(x, v):
    """Eq. 13 with ``dt = 1``; particles stop on the cube's faces."""
    x = x + v
    out = (x < 0.0) | (x > 1.0)
    return np.clip(x, 0.0, 1.0), np.where(out, 0.0, v)


def mutate(x, t, sigma, rng):
    """Eq. 14: ``x* = x (1 + m N(0, sigma))`` with ``m = 1 / t``, kept in the cube."""
    return np.clip(x * (1.0 + (1.0 / t) * rng.normal(0.0, sigma, x.shape)), 0.0, 1.0)


def update_bests(x, f, pbest, pbest_f):
    """Step 2: personal bests where a particle improved; returns the new bests and the leader."""
    better = f < pbest_f
    pbest = np.where(better[:, None], x, pbest)
    pbest_f = np.where(better, f, pbest_f)
    return pbest, pbest_f, int(np.argmin(pbest_f))


def swarm_radius(x):
    """Largest distance of a particle from the swarm's mean position."""
    return float(np.sqrt(((x - x.mean(axis=0)) ** 2).sum(axis=1)).max())


def tvac_coefficients(t: int, iterations: int) -> tuple[float, float, float]:
    """``(w, a1, a2)`` of the time-varying schedule at iteration ``t`` of ``iterations``."""
    f = t / max(iterations, 1)
    return 0.9 - 0.5 * f, 2.5 - 2.0 * f, 0.5 + 2.0 * f


@dataclass
class ParticleSwarm:
    """A particle swarm over ``[0, 1]^dim``; see the module docstring for the variants.

    Defaults: 60 particles, 150 iterations, Clerc and Kennedy's constriction coefficients
    (a common PSO default; the paper gives none), ``sigma = 0.1``, ``v_max = 0.2``.
    """

    swarm_size: int = 60
    iterations: int = 150
    #: the constriction coefficients, written only here (:func:`~mavplan.optimisers.make_optimiser` and the
    #: planner's settings take them from these fields)
    w: float = 0.7298
    a1: float = 1.49618
    a2: float = 1.49618
    sigma: float = 0.1
    v_max: float = 0.2
    mutation: bool = True
    #: "constant" (w, a1, a2 as given) or "tvac" (the apso schedule; w, a1, a2 ignored)
    schedule: str = "constant"
    #: stop when the swarm radius is below this fraction of the cube's diagonal (1e-3 %)
    radius_tol: float = 1e-5
    #: stop after this many iterations without a better best (0: never, as in the paper)
    patience: int = 0

    @property
    def name(self) -> str:
        if self.schedule == "tvac":
            return "apso"
        return "mpso" if self.mutation else "pso"

    def coefficients(self, t: int) -> tuple[float, float, float]:
        if self.schedule == "tvac":
            return tvac_coefficients(t, self.iterations)
        return self.w, self.a1, self.a2

    def minimise(self, cost: BatchCost, dim: int, seed: int, init: np.ndarray | None = None) -> OptimiseResult:
        """Minimise ``cost`` over ``[0, 1]^dim``; the same seed gives the same result."""
        rng = np.random.default_rng(seed)
        x = with_init(rng.random((self.swarm_size, dim)), init)  # step 1
        v = rng.uniform(-self.v_max, self.v_max, x.shape)
        f = np.asarray(cost(x), float)
        pbest, pbest_f = x.copy(), f.copy()
        g = int(np.argmin(pbest_f))
        history = [float(pbest_f[g])]
        stop_radius = self.radius_tol * np.sqrt(dim)
        stopped = "iterations"
        t = since = 0
        for t in range(1, self.iterations + 1):
            w, a1, a2 = self.coefficients(t)
            v = update_velocity(v, x, pbest, pbest[g], w, a1, a2, self.v_max, rng)
            x, v = update_position(x, v)
            if self.mutation:
                x = mutate(x, t, self.sigma, rng)
            f = np.asarray(cost(x), float)
            pbest, pbest_f, g = update_bests(x, f, pbest, pbest_f)
            history.append(float(pbest_f[g]))
            since = since + 1 if history[-1] >= history[-2] else 0
            if swarm_radius(x) < stop_radius:  # step 5 (ii)
                stopped = "converged"
                break
            if self.patience and since >= self.patience:
                stopped = "stalled"
                break
        evaluations = self.swarm_size * (t + 1)
        return OptimiseResult(
            pbest[g].copy(),
            float(pbest_f[g]),
            np.array(history),
            evaluations,
            t,
            stopped,
            history_evaluations=self.swarm_size * np.arange(1, t + 2),
        )
