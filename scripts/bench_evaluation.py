"""Benchmark a plan's evaluation at one time (what every Runge-Kutta replay of a plan calls)
against numpy's ``chebval`` on the same series, in the same process.

**Baseline**: ``numpy.polynomial.chebyshev.chebval`` on the piece's coefficients (what the
package called before, one array operation per coefficient). **Ours**: ``ChebyshevPath`` at one
time, i.e. :func:`sphere_rotors.planning.quadrature.clenshaw_at` (the same operations on Python
floats), on the circles of the steering plan of the paper case (k = 2.5, c = 0.02) and of its
refinement (degree up to 4097): microseconds per evaluation at random times, the ratio, and that
the values are equal to the last bit (a difference exits 1). No absolute-time bar. Usage::

    .venv/bin/python scripts/bench_evaluation.py [--points 400]
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np
from numpy.polynomial import chebyshev as C

from sphere_rotors.planning.planner import plan_motion
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.quadrature import ChebyshevPath
from sphere_rotors.planning.refine import refine_plan
from sphere_rotors.planning.refine_options import RefineOptions
from sphere_rotors.simulation.robot import build_robot

START = (0.0, 0.0, 3 * math.pi / 4, 2.0, 2.0)
GOAL = (0.0,) * 5


def _timed(fn, args) -> tuple[float, list]:
    t0 = time.perf_counter()
    out = [fn(a) for a in args]
    return (time.perf_counter() - t0) / max(len(args), 1) * 1e6, out


def _cheb_baseline(path: ChebyshevPath):
    def at(t: float):
        x = 2.0 * min(max(t, 0.0), path.duration) / path.duration - 1.0
        return np.asarray(C.chebval(np.asarray(x), path.coef.T), dtype=float)

    return at


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=400, help="random times per piece kind")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    robot = build_robot(k=2.5, c=0.02)
    steer = plan_motion(START, GOAL, robot.planner_params, PlannerOptions()).plan
    refined = refine_plan(steer, GOAL, RefineOptions(objective="rotor_effort"))
    if not refined.converged:
        print(f"error: the refinement did not converge ({refined.message})", file=sys.stderr)
        return 2
    kinds = {"steering circles": steer, "refined path": refined.plan}
    ok = True
    print(f"{'series':<18} {'baseline [us]':>14} {'ours [us]':>10} {'ratio':>7}  equal  degrees")
    for label, plan in kinds.items():
        paths = [p.path if hasattr(p, "path") else p for s in plan.segments for p in s.pieces]
        paths = [p for p in paths if isinstance(p, ChebyshevPath)]
        tb = to = 0.0
        equal = True
        for path in paths:
            t = rng.uniform(0.0, path.duration, max(args.points // len(paths), 2)).tolist()
            b_us, b = _timed(_cheb_baseline(path), t)
            o_us, o = _timed(path, t)
            tb, to = tb + b_us, to + o_us
            equal &= all(np.array_equal(x, y) for x, y in zip(b, o, strict=True))
        degrees = sorted(p.degree for p in paths)
        print(f"{label:<18} {tb / len(paths):14.1f} {to / len(paths):10.1f} {tb / to:7.2f}  "
              f"{equal!s:<5}  {degrees[0]}-{degrees[-1]} ({len(paths)} pieces)")  # fmt: skip
        ok &= equal
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
