"""How a plan is timed for execution: the time law and the margins of the limits."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..schema import Options, option, subset

#: Time laws by name.
TIME_LAWS = ("optimal", "uniform")


@dataclass(frozen=True)
class TimingOptions(Options):
    """The time law and the fractions of the robot's limits a time plan may use (the
    ``[simulation]`` keys of the same names; ``law`` is ``time_law`` there)."""

    law: str = option("optimal", choices=TIME_LAWS, name="time_law", group="timing",
                      help="the time-optimal execution of the path under the limits (optimal), or "
                      "the smallest uniform slow-down that fits them (uniform)")  # fmt: skip
    friction_margin: float = option(0.5, ge=1e-3, le=10.0, group="timing",
                                    help="fraction of μ the timing may use")  # fmt: skip
    speed_margin: float = option(0.8, ge=1e-3, le=1.0, group="timing",
                                 help="fraction of the rotor actuators' ctrlrange")  # fmt: skip
    force_margin: float = option(0.8, ge=1e-3, le=1.0, group="timing",
                                 help="fraction of the rotor actuators' forcerange")  # fmt: skip

    @classmethod
    def of(cls, settings: Any) -> TimingOptions:
        """The timing options of any options holding them (a scenario's ``[simulation]``)."""
        return subset(settings, cls)


#: Default margins: fractions of μ, ctrlrange and forcerange the time plan may use.
FRICTION_MARGIN = TimingOptions.friction_margin
SPEED_MARGIN = TimingOptions.speed_margin
FORCE_MARGIN = TimingOptions.force_margin
