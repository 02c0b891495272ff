"""Range messages show the value unrounded: a value just outside its range never reads as inside
it ("4 is outside [0.25, 4]" for 4.0000001 on c85190e; issue 36)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphere_rotors.cli import main
from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.planning.optimal.motion import MotionOptions
from sphere_rotors.planning.params import ParameterError
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.schema import number_text, options_of
from sphere_rotors.planning.state import check_state
from sphere_rotors.planning.timing.options import TimingOptions
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.settings import RobotSettings

CLASSES = (PlannerOptions, RobotSettings, Faults, FeedbackOptions, TimingOptions, MotionOptions)
SHOWN = r"(?:got |: )(-?[0-9][0-9.e+-]*)"


def _outside(o) -> list[float]:
    """Floats just outside the closed ends of option ``o``'s range (the next representable)."""
    out = []
    if o.kind == "float" and o.le is not None:
        out.append(float(np.nextafter(o.le, math.inf)))
    if o.kind == "float" and o.ge is not None:
        out.append(float(np.nextafter(o.ge, -math.inf)))
    out += [float(b) for b in (o.gt, o.lt) if o.kind == "float" and b is not None and b != 0]
    return out


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_a_value_next_to_a_bound_is_shown_as_outside_it(cls):
    import re

    checked = 0
    for o in options_of(cls):
        for v in _outside(o):
            with pytest.raises(ParameterError) as e:
                o.check(v)
            m = re.search(SHOWN, str(e.value))
            assert m, str(e.value)
            assert float(m.group(1)) == v, (str(e.value), v)  # reads back as the value itself
            # The bounds shown are the bounds (π/4 is not shown as 0.785398).
            bounds = {b for b in (o.gt, o.ge, o.lt, o.le) if b is not None}
            shown = re.search(r"[\[(](-?[0-9.e+-]+), (-?[0-9.e+-]+)[\])]", str(e.value))
            if shown and len(bounds) == 2:
                assert {float(shown.group(1)), float(shown.group(2))} == bounds, str(e.value)
            checked += 1
    assert checked or cls in (TimingOptions, MotionOptions)


def test_number_text_is_unrounded_and_plain():
    assert number_text(4.0000001) == "4.0000001"
    assert number_text(4.0) == "4" and number_text(7) == "7" and number_text(0.25) == "0.25"
    assert number_text(1e-09) == "1e-09" and number_text(-0.1) == "-0.1"
    assert number_text(1e6) == "1e+06" and number_text(1000000.0000001) == "1000000.0000001"
    x = float(np.nextafter(100.0, 200.0))
    assert float(number_text(x)) == x


def test_the_plant_scale_range_message_from_the_command_line(capsys, tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text('name = "s"\nstart = [0, 0, 0.4, 0.3, 0.2]\ngoal = [0, 0, 0, 0, 0]\n'
                        "[faults]\nplant_k_scale = 4.0000001\n", encoding="utf-8")  # fmt: skip
    assert main(["plan", str(scenario)]) == 2
    err = capsys.readouterr().err
    assert "plant_k_scale: 4.0000001 is outside the supported range [0.25, 4]" in err, err


def test_state_bounds_show_the_value_unrounded():
    with pytest.raises(ParameterError, match=r"x = 1000000.0000001 is beyond ±1e\+06 m"):
        check_state("start", [0, 0, 0, 1000000.0000001, 0])
