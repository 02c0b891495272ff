"""Iterative steering on the nilpotent approximation (Section III-B): the options, the circle
controls and their exact integration, the step laws and the loop of each part."""

from .circles import FAST_MAX_DEGREE, Circle, CirclePiece, integrate_circle, integrate_iteration
from .laws import (
    GOOD_FRACTION,
    MAX_BACKTRACKS,
    PARTS,
    RHO_GROW,
    RHO_SHRINK,
    Iteration,
    IterationLog,
    heading_paper_bound,
    heading_step,
    part_error,
    position_paper_bound,
    position_step,
    steering_iteration,
    step_radius,
)
from .loop import (
    BUDGET_FACTOR,
    BUDGET_SLACK,
    MAX_BUDGET,
    PartResult,
    iteration_budget,
    steer_heading,
    steer_position,
)
from .options import ETA_LAWS, HALF_PI, SteeringOptions

__all__ = [
    "BUDGET_FACTOR",
    "BUDGET_SLACK",
    "ETA_LAWS",
    "FAST_MAX_DEGREE",
    "GOOD_FRACTION",
    "HALF_PI",
    "MAX_BACKTRACKS",
    "MAX_BUDGET",
    "PARTS",
    "RHO_GROW",
    "RHO_SHRINK",
    "Circle",
    "CirclePiece",
    "Iteration",
    "IterationLog",
    "PartResult",
    "SteeringOptions",
    "heading_paper_bound",
    "heading_step",
    "integrate_circle",
    "integrate_iteration",
    "iteration_budget",
    "part_error",
    "position_paper_bound",
    "position_step",
    "steer_heading",
    "steer_position",
    "steering_iteration",
    "step_radius",
]
