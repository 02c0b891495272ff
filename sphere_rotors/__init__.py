"""sphere_rotors: motion planning for a spherical rolling robot driven by two internal rotors.

Reference implementation of Morinaga, Svinin and Yamamoto, "A Motion Planning Strategy for a
Spherical Rolling Robot Driven by Two Internal Rotors", IEEE T-RO 30(4), 2014, with MuJoCo
physics validation. State order everywhere: (ϑ, ϕ, ψ, x, y).
"""

# ruff: noqa: E402 (the handlers first)
# First: a Ctrl-C or SIGTERM while the command line starts (the imports below) ends it cleanly.
from .interrupts import exit_at_once_while_starting

exit_at_once_while_starting()

from .app.scenario_files import Scenario, ScenarioError, load_scenario
from .planning.params import ParameterError, RobotParams
from .planning.plan import Plan, PlanSample
from .planning.planner import PlannerOptions, PlanResult, plan_motion
from .planning.status import Status
from .planning.steering import SteeringOptions
from .version import __version__

__all__ = [
    "ParameterError",
    "Plan",
    "PlanResult",
    "PlanSample",
    "PlannerOptions",
    "RobotParams",
    "Scenario",
    "ScenarioError",
    "Status",
    "SteeringOptions",
    "__version__",
    "load_scenario",
    "plan_motion",
]
