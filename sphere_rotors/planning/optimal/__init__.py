"""The fastest realisable motion between two states: a minimum-time planner on the chart-free model
that crosses the singular line (issue 16). :func:`plan_fastest` is the entry point."""

from .motion import MotionOptions, MotionResult, bang_coast_bang, plan_fastest

__all__ = ["MotionOptions", "MotionResult", "bang_coast_bang", "plan_fastest"]
