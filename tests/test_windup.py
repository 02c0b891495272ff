"""The servos' set-point window (control/windup.py): the cut against the torque's window, the
window of the shipped servos, and what it keeps from a pair that cannot follow in MuJoCo."""

from __future__ import annotations

import numpy as np
import pytest

from sphere_rotors.control.windup import MARGIN, SetpointWindow
from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.planning.planner import plan_motion
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.timing.options import TimingOptions
from sphere_rotors.simulation import tracking
from sphere_rotors.simulation.commands import setpoints
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.pipeline import robot_for
from sphere_rotors.simulation.plant import PlantRun, plant_for

START = (0.0, 0.0, 0.3, 0.2, 0.1)
GOAL = (0.0, 0.0, 0.0, 0.0, 0.0)
WEAK = {"weak_pair": "y", "weak_force": 0.3}


def test_a_command_within_the_window_is_kept_and_one_beyond_it_is_cut_to_its_edge():
    w = SetpointWindow(damping=0.005, saturation=0.002, margin=0.5)
    h, angle, speed = 0.005, 1.0, 20.0
    centre = angle + speed * h + w.damping * speed  # the error that holds the speed, after h
    setpoint = centre - 0.1  # 0.1 rad inside the window
    assert w.command(3.0, setpoint, angle, speed, h) == 3.0
    for u, edge in ((1e3, 1.0), (-1e3, -1.0)):
        cut = w.command(u, setpoint, angle, speed, h)
        after = setpoint + cut * h - (angle + speed * h)
        assert after == pytest.approx(w.damping * speed + edge * (w.saturation + w.margin))
        assert abs(cut) < abs(u)


def test_the_window_of_the_shipped_servos_is_their_force_range_over_kp():
    robot = robot_for(parse_scenario({"name": "w", "start": list(START), "goal": list(GOAL)}))
    w = SetpointWindow.of_servo(robot.servo_lead, robot.force_limit, robot.physical.Jr)
    assert w is not None and w.margin == MARGIN
    a = robot.actuator_ids[0]
    kp = float(robot.model.actuator_gainprm[a][0])
    kv = -float(robot.model.actuator_biasprm[a][2])
    assert w.saturation == pytest.approx(float(robot.model.actuator_forcerange[a][1]) / kp)
    assert w.damping == pytest.approx(kv / kp)
    assert SetpointWindow.of_servo((0.0, 0.0), robot.force_limit, robot.physical.Jr) is None


def _tracked_weak_pair():
    """A motion tracked with LQR on a plant whose y pair has 0.3 of its force: the set-point
    error at the end of a 1 s rest, and the end state."""

    def sc(**faults):
        return parse_scenario({"name": "w", "start": list(START), "goal": list(GOAL),
                               "robot": {"k": 4.0}, "faults": faults})  # fmt: skip

    nominal = robot_for(sc())
    res = plan_motion(START, GOAL, nominal.planner_params, PlannerOptions())
    assert res.converged
    tp = nominal.time_plan(res.plan, TimingOptions())
    run = PlantRun(plant_for(sc(**WEAK), nominal), Faults(**WEAK), 0, START, GOAL)
    run.reset(START)
    tr = tracking.track_plan(tp.plan, nominal, run, FeedbackOptions(), tail_time=1.0,
                             time_scale=tp.time_scale)  # fmt: skip
    pb = tr.playback
    error = np.subtract(setpoints(nominal, pb.final_physics_state),
                        run.data.actuator_length[list(nominal.actuator_ids)])  # fmt: skip
    return nominal, error, pb.trace.state[-1]


def test_a_pair_that_cannot_follow_keeps_its_set_point_within_the_window(monkeypatch):
    nominal, error, end = _tracked_weak_pair()
    w = SetpointWindow.of_servo(nominal.servo_lead, nominal.force_limit, nominal.physical.Jr)
    assert np.abs(error).max() <= w.saturation + w.margin
    assert np.abs(end - np.asarray(GOAL)).max() < 0.1
    # Without it the set-point of the weak pair winds up by tens of radians and the motion
    # ends far off (measured: 29 rad, ψ 3.3 rad off).
    monkeypatch.setattr(tracking.SetpointWindow, "of_servo", staticmethod(lambda *a: None))
    _, wound, off = _tracked_weak_pair()
    assert np.abs(wound).max() > 10 * (w.saturation + w.margin)
    assert np.abs(off - np.asarray(GOAL)).max() > 1.0
