"""A scenario: start and goal, and the settings of the robot, the planner (and its minimum-time
optimiser), the simulation, its faults and the closed loop's feedback.

Reading and writing scenario files (TOML) is the application's
(:mod:`sphere_rotors.app.scenario_files`); the robot a scenario names is built by
:func:`sphere_rotors.simulation.pipeline.robot_for`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..planning.feedback import FeedbackOptions
from ..planning.motion_options import MotionOptions
from ..planning.planner_options import PlannerOptions
from .faults import Faults
from .settings import RobotSettings, SimulationSettings


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario. States in the order (ϑ, ϕ, ψ, x, y)."""

    name: str
    start: tuple[float, ...]
    goal: tuple[float, ...]
    description: str = ""
    robot: RobotSettings = field(default_factory=RobotSettings)
    planner: PlannerOptions = field(default_factory=PlannerOptions)
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    path: Path | None = None
    faults: Faults = field(default_factory=Faults)
    feedback: FeedbackOptions = field(default_factory=FeedbackOptions)
    optimal: MotionOptions = field(default_factory=MotionOptions)


#: The option sections of a scenario, with their options classes (in file order).
SECTIONS: dict[str, type] = {"robot": RobotSettings, "planner": PlannerOptions,
                             "optimal": MotionOptions, "simulation": SimulationSettings,
                             "faults": Faults, "feedback": FeedbackOptions}  # fmt: skip
