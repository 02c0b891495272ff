"""The plan's exact controls as plain data: what a user needs to replay a plan with their own
integrator (``plan_exact.json``, format :data:`FORMAT` version :data:`VERSION`; docs/replay.md).

``plan.csv`` and ``plan.npz`` sample the plan every 0.01 s, which cannot rebuild it: rotor speeds
interpolated between samples drift (0.019 m after a 30 m minimum-time motion). This export holds
the controls themselves, piece by piece, in the plan's nominal time:

- ``rotor_speeds``: rotor pair speeds q̇1, q̇2 [rad/s] linear between ``knots`` [s] (the
  minimum-time motion's launch, cruise and landing; a geodesic roll of the trivial manoeuvres is
  one interval of constant speeds, (68)-(69));
- ``circle``: the steering's circle of inputs u = (ϑ̇, ϕ̇) = r (cos(θ + σωt), sin(θ + σωt)) of
  (33)-(34), (43)-(46), whose rotor speeds follow from the state by (11);
- ``ritz``: the optimal refinement's inputs u = m cos(z0 + B(τ) b) ⊙ (D(τ) b) / T, τ = t/T,
  B_j = (1 − cos jπτ)/(jπ), D_j = sin jπτ (j = 1 … M).

Integrating ẋ = H(x) q̇ of (7)-(8) (:func:`~sphere_rotors.planning.model.control_matrix_H`)
piece after piece from ``start`` gives ``final_state`` (ϑ and ψ modulo 2π) to the integrator's
accuracy; the plan's timing law only re-times each segment, the path and end state are those of
nominal time.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .optimal.gravity_path import GravityPath
from .optimal.rotor_path import RotorPath
from .plan import Plan
from .planner import PlanResult
from .refine import RefinedPiece
from .steering.circles import CirclePiece
from .trivial import GeodesicRoll

#: The export's ``format`` entry, and its version (changed when an entry changes meaning).
FORMAT = "sphere_rotors.plan_exact"
VERSION = 1


def _floats(a: Any) -> list:
    return np.asarray(a, dtype=float).tolist()


def piece_controls(piece: object, c: float) -> dict[str, Any]:
    """One piece's controls as plain data (see the module docstring), rotor speeds for the
    rotor ratio ``c``.

    Raises
    ------
    TypeError
        For a piece of a kind this format does not describe.
    """
    if isinstance(piece, RotorPath):
        return {"type": "rotor_speeds", "kind": piece.kind, "duration": piece.duration,
                "knots": _floats(piece.knots),
                "speeds": _floats(piece.speeds * (piece.params.c / c))}  # fmt: skip
    if isinstance(piece, GravityPath):  # the same controls, for the gravity model's robot
        return {"type": "rotor_speeds", "kind": piece.kind, "duration": piece.duration,
                "knots": _floats(piece.knots),
                "speeds": _floats(piece.speeds * (piece.model.params.c / c))}  # fmt: skip
    if isinstance(piece, GeodesicRoll):
        q = _floats(piece.rotor_speeds(np.zeros(2), c))
        return {"type": "rotor_speeds", "kind": piece.kind, "duration": piece.duration,
                "knots": [0.0, piece.duration], "speeds": q}  # fmt: skip
    if isinstance(piece, CirclePiece):
        k = piece.circle
        return {"type": "circle", "kind": piece.kind, "duration": piece.duration,
                "r": k.r, "theta": k.theta, "sigma": k.sigma, "omega": k.omega}  # fmt: skip
    if isinstance(piece, RefinedPiece):
        return {"type": "ritz", "kind": piece.kind, "duration": piece.duration,
                "coef": _floats(piece.coef), "z0": _floats(piece.z0), "bound": piece.bound}  # fmt: skip
    raise TypeError(f"no exact export for a plan piece of type {type(piece).__name__}")


def plan_controls(plan: Plan) -> list[dict[str, Any]]:
    """The segments of ``plan`` with their pieces' controls (:func:`piece_controls`)."""
    c = plan.params.c
    return [
        {"part": seg.part, "iteration": seg.iteration, "t0": seg.t0, "duration": seg.duration,
         "pieces": [piece_controls(p, c) for p in seg.pieces]}
        for seg in plan.segments
    ]  # fmt: skip


def replay_export(result: PlanResult) -> dict[str, Any]:
    """The exact replay export of a plan result (``plan_exact.json``): format and version, the
    model's parameters, start, goal, the planner's end state and tolerance, the timing law and
    every segment's controls."""
    plan = result.plan
    model = "x' = H(x) qdot, (7)-(8); state (theta, phi, psi, x, y) [rad, rad, rad, m, m]"
    gravity = [p for seg in plan.segments for p in seg.pieces if isinstance(p, GravityPath)]
    if gravity:  # a plan for a centre-of-mass offset: exact for the gravity model only
        model = (f"the gravity model (docs/guide/gravity.md) with com_offset "
                 f"{list(gravity[0].model.offset)} m, from rest (L = 0); state (theta, phi, psi, "
                 "x, y) [rad, rad, rad, m, m]")  # fmt: skip
    return {
        "format": FORMAT,
        "version": VERSION,
        "model": model,
        "params": {"R": plan.params.R, "k": plan.params.k, "c": plan.params.c},
        "start": list(plan.start),
        "goal": list(result.goal),
        "final_state": list(plan.final_state),
        "tol": result.options.tol,
        "tol_units": "rad and radii R (positions compared in units of R)",
        "method": result.method,
        "duration": plan.duration,
        "timing": plan.timing,
        "segments": plan_controls(plan),
    }
