"""The state estimator (sphere_rotors.estimation): SO(3) helpers against scipy, the output
covariance's Jacobian against finite differences of the project's chart, the filter's accuracy
on a played 1.5 m minimum-time motion at issue 34's sensor levels against the truth, the exact
handling of delayed measurements, the covariance's consistency (NEES, Monte Carlo), the rolling
constraint, reproducibility and bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from sphere_rotors.estimation.eskf import ErrorStateFilter, FilterOptions
from sphere_rotors.estimation.estimator import Estimator, Reading
from sphere_rotors.estimation.online import SensorStream
from sphere_rotors.estimation.run import accuracy, estimator_accuracy, run_filter
from sphere_rotors.estimation.sensors import (
    DEG,
    AttitudeSpec,
    GyroSpec,
    PositionSpec,
    SensorSuite,
    Stream,
    Truth,
    fused_imu,
    issue_suite,
    measure,
)
from sphere_rotors.estimation.so3 import exp_so3, log_so3
from sphere_rotors.planning.model import montana_matrix
from sphere_rotors.planning.orientation import contact_angles_from_matrix, orientation_matrix
from sphere_rotors.planning.status import Status

#: The bias error at the end of the run must be within this [rad/s]: a tenth of the 0.5 °/s
#: the gyro starts with.
BIAS_BOUND = 0.05 * DEG


@pytest.fixture(scope="module")
def truth() -> Truth:
    """A played minimum-time motion of the MJCF robot: 1.5 m and 0.5 rad of heading, with 2 s
    of rest before (the estimator settles) and 1 s after."""
    from sphere_rotors import load_scenario
    from sphere_rotors.planning.methods import plan_by_method
    from sphere_rotors.planning.planner_options import PlannerOptions
    from sphere_rotors.simulation.pipeline import robot_for
    from sphere_rotors.simulation.playback import play_plan

    robot = robot_for(load_scenario("long_translation"))
    res = plan_by_method((0, 0, 0, 0, 0), (0, 0, 0.5, 1.5, 0), robot.planner_params,
                         PlannerOptions(), robot.time_limits())  # fmt: skip
    assert res.status is Status.CONVERGED
    tr = play_plan(res.plan, robot).trace
    assert np.linalg.norm(tr.pos[-1, :2] - tr.pos[0, :2]) > 1.4
    return Truth.from_quaternions(tr.t, tr.quat, tr.pos[:, :2]).with_rest(2.0, 1.0)


def test_so3_exp_and_log_agree_with_scipy():
    rng = np.random.default_rng(1)
    vs = [rng.normal(size=3) * s for s in (1e-10, 1e-5, 0.3, 2.0, 3.0)]
    vs.append(np.array([0.0, 0.0, math.pi - 1e-6]))
    for v in vs:
        ref = Rotation.from_rotvec(v).as_matrix()
        np.testing.assert_allclose(exp_so3(v), ref, atol=1e-12)
        np.testing.assert_allclose(exp_so3(log_so3(ref)), ref, atol=1e-9)


def test_the_output_covariance_jacobian_is_the_derivative_of_the_chart():
    """∂(ϑ, ϕ, ψ)/∂η (η a world rotation vector) is Montana's A(x)[:3]: against central
    differences of the project's contact_angles_from_matrix."""
    x = np.array([0.4, -0.3, 1.2, 0.0, 0.0])
    rot = orientation_matrix(*x[:3])
    h = 1e-6
    fd = np.stack([(contact_angles_from_matrix(exp_so3(h * e) @ rot)
                    - contact_angles_from_matrix(exp_so3(-h * e) @ rot)) / (2 * h)
                   for e in np.eye(3)], -1)  # fmt: skip
    np.testing.assert_allclose(montana_matrix(x, 1.0)[:3], fd, atol=1e-8)


@pytest.fixture(scope="module")
def issue_run(truth):
    suite = issue_suite()
    meas = measure(truth, suite, 0)
    run = run_filter(meas, suite, 1.0)
    return suite, meas, run, accuracy(run, truth, meas)


@pytest.mark.slow
def test_the_estimate_is_well_below_the_raw_measurement_error(issue_run, truth):
    """Issue 34's worst levels (BNO085 3.5°, mocap 0.5° and 1 mm, 20 ms delay, MPU-6050 gyro
    with a 0.5 °/s bias): the filtered attitude's RMS error is below half of the best attitude
    sensor's raw error, the position's below the raw mocap error, and the bias converges."""
    suite, _, run, acc = issue_run
    assert run.dropped == 0
    assert acc.attitude_rms < 0.5 * min(acc.raw_attitude_rms), acc
    assert acc.raw_position_rms is not None
    assert acc.position_rms < acc.raw_position_rms, acc
    # The raw errors are the specs' (per-axis std × √3 and × √2), so the comparison is fair.
    assert acc.raw_attitude_rms[1] == pytest.approx(suite.attitude[1].noise * math.sqrt(3), 0.1)
    assert acc.raw_position_rms == pytest.approx(suite.position.noise * math.sqrt(2), 0.1)
    assert acc.bias_error < BIAS_BOUND, acc.bias_error / DEG
    assert acc.bias_error < 3.0 * acc.bias_std
    # The estimate is in the project's state order: (ϑ, ϕ, ψ, x, y) of the truth's chart.
    rot, xy = truth.at(run.t[-1:])
    want = contact_angles_from_matrix(rot[0], reference=run.state[-1, :3])
    np.testing.assert_allclose(run.state[-1, :3], want, atol=0.01)
    np.testing.assert_allclose(run.state[-1, 3:], xy[0], atol=3e-3)


def _feed(meas, suite, *, use_stamps: bool, until: float):
    """Drive a filter by hand: gyro to ``until``; each measurement handed over when it arrives,
    either with its stamp (``use_stamps``) or as if sampled at its arrival (no delay handling)."""
    a0, p0 = meas.attitude[1], meas.position
    f = ErrorStateFilter(suite, 1.0, FilterOptions(), t0=meas.gyro.t[0],
                         rotation=a0.value[0], position=p0.value[0],
                         rotation_std=a0.noise, position_std=p0.noise)  # fmt: skip
    # Ties (same arrival and stamp) in the order of the sensors' delays: the order in which
    # the delayed stream delivers them (the attitude update is nonlinear, so order matters).
    delays = [a.delay for a in suite.attitude]
    events = [(s.arrival[j], s.stamp[j], delays[i], "a", s.value[j], s.noise)
              for i, s in enumerate(meas.attitude) for j in range(1, s.stamp.size)]  # fmt: skip
    events += [(p0.arrival[j], p0.stamp[j], suite.position.delay, "p", p0.value[j], p0.noise)
               for j in range(1, p0.stamp.size)]  # fmt: skip
    events.sort(key=lambda e: (e[0], e[1], e[2]))
    e = 0
    g = meas.gyro
    for k in range(g.t.size - 1):
        if g.t[k + 1] > until:
            break
        f.propagate(g.t[k + 1], g.rate[k])
        while e < len(events) and events[e][0] <= g.t[k + 1] + 1e-9:
            _, stamp, _, kind, value, noise = events[e]
            when = min(stamp, f.time) if use_stamps else f.time
            (f.update_attitude if kind == "a" else f.update_position)(when, value, noise)
            e += 1
    return f


@pytest.mark.slow
def test_delayed_measurements_are_handled_exactly(truth):
    """Measurements 20, 5 and 12 ms late (so arriving out of their stamps' order), re-propagated
    from their stamps, give the same estimate as the same measurements processed on time in
    stamp order; applying them at their arrival instead is measurably worse (the test can
    fail)."""
    suite = SensorSuite(GyroSpec(), (fused_imu(delay=0.02), AttitudeSpec(noise=0.5 * DEG,
                        delay=0.005)), PositionSpec(delay=0.012))  # fmt: skip
    meas = measure(truth, suite, 3)
    t_cut = 3.0  # during the motion
    late = _feed(meas, suite, use_stamps=True, until=t_cut).estimate()
    # On time: the same measurements (those that arrived by the filter's last gyro time), each
    # at its stamp.
    ontime = dataclasses.replace(meas, attitude=tuple(_arrived(s, late.t) for s in meas.attitude),
                                 position=_arrived(meas.position, late.t))  # fmt: skip
    ref = _feed(ontime, suite, use_stamps=True, until=t_cut).estimate()
    np.testing.assert_allclose(late.rotation, ref.rotation, atol=1e-12)
    np.testing.assert_allclose(late.state, ref.state, atol=1e-12)
    np.testing.assert_allclose(late.error_covariance, ref.error_covariance, atol=1e-15)
    naive = _feed(meas, suite, use_stamps=False, until=t_cut).estimate()
    rot, _ = truth.at(np.array([late.t]))
    err = lambda est: float(np.linalg.norm(log_so3(rot[0] @ est.rotation.T)))  # noqa: E731
    assert err(naive) > 3 * err(late), (err(naive), err(late))


def _arrived(s: Stream, t_cut: float) -> Stream:
    keep = s.arrival <= t_cut + 1e-9
    return Stream(s.stamp[keep], s.stamp[keep], s.value[keep], s.true[keep], s.noise)


def _nis_inside(values: np.ndarray, dof: int) -> bool:
    """The mean of ``values`` (NIS samples of ``dof`` degrees of freedom) is inside the
    two-sided 99 % band of χ²(dof·N)/N."""
    lo, hi = chi2.ppf([0.005, 0.995], dof * values.size) / values.size
    return bool(lo < values.mean() < hi)


@pytest.mark.slow
def test_the_covariance_is_consistent(truth):
    """Monte Carlo over 12 seeds at issue 34's worst levels, against the MuJoCo truth.

    - NEES of the 8-dimensional error state, averaged over the seeds at checkpoints every
      0.25 s: at least 90 % of them inside the two-sided 99 % band of χ²(8·12)/12.
    - NIS of each run's attitude (3 dof) and position (2 dof) updates: the run's mean inside
      its two-sided 99 % χ² band in at least 11 of the 12 runs, for each sensor kind.
    - The same check fails for a filter told a third of the attitude noise (the test can fail).
    """
    suite, m_runs = issue_suite(), 12
    # The MJCF robot rolls without slip to 1e-7 m over the run: the filter's slip density is
    # set near that truth (the default 1e-3 m/√s, for a real floor, is conservative: NEES ≈ 5).
    opts = FilterOptions(slip_noise=1e-4)
    every = max(1, round(0.25 * suite.gyro.rate))
    total = None
    nis_ok = {"attitude": 0, "position": 0}
    for seed in range(m_runs):
        meas = measure(truth, suite, 100 + seed)
        run = run_filter(meas, suite, 1.0, opts)
        n = accuracy(run, truth, meas).nees[every::every]
        total = n if total is None else total + n
        nis_ok["attitude"] += _nis_inside(run.nis_attitude, 3)
        nis_ok["position"] += _nis_inside(run.nis_position, 2)
    mean = total / m_runs
    lo, hi = chi2.ppf([0.005, 0.995], 8 * m_runs) / m_runs
    inside = float(np.mean((mean > lo) & (mean < hi)))
    assert inside >= 0.9, (inside, lo, hi, np.round(mean, 2).tolist())
    assert min(nis_ok.values()) >= m_runs - 1, nis_ok
    # Overconfident: the filter believes the attitude sensors three times better than they are.
    meas = measure(truth, suite, 100)
    told = dataclasses.replace(suite, attitude=tuple(dataclasses.replace(a, noise=a.noise / 3)
                                                     for a in suite.attitude))  # fmt: skip
    run = run_filter(meas, told, 1.0, opts)
    assert not _nis_inside(run.nis_attitude, 3)
    assert np.mean(accuracy(run, truth, meas).nees[every::every]) > hi


@pytest.mark.slow
def test_the_rolling_constraint_links_rotation_and_position(truth):
    """Without a position sensor, the centre follows from the gyro through the rolling
    constraint (a few mm after 1.5 m); a random-walk model instead loses it."""
    suite = SensorSuite(GyroSpec(), (fused_imu(magnetometer=False), AttitudeSpec(noise=0.5 * DEG)),
                        None)  # fmt: skip
    meas = measure(truth, suite, 5)
    start = truth.xy[0]
    rolled = accuracy(run_filter(meas, suite, 1.0, position=start), truth, meas)
    walked = accuracy(run_filter(meas, suite, 1.0, FilterOptions(rolling=False), position=start),
                      truth, meas)  # fmt: skip
    assert rolled.position_max < 0.02, rolled.position_max
    assert walked.position_max > 1.0, walked.position_max


@pytest.mark.slow
def test_same_seed_same_numbers(truth):
    suite = issue_suite(delay=0.01)
    a, b = measure(truth, suite, 7), measure(truth, suite, 7)
    np.testing.assert_array_equal(a.gyro.rate, b.gyro.rate)
    np.testing.assert_array_equal(a.attitude[0].value, b.attitude[0].value)
    np.testing.assert_array_equal(a.position.value, b.position.value)
    ra, rb = run_filter(a, suite, 1.0), run_filter(b, suite, 1.0)
    np.testing.assert_array_equal(ra.state, rb.state)
    c = measure(truth, suite, 8)
    assert not np.array_equal(a.gyro.rate, c.gyro.rate)


@pytest.mark.parametrize(("make", "field"), [
    (lambda: GyroSpec(noise=-1e-3), "noise"),
    (lambda: GyroSpec(bias=float("nan")), "bias"),
    (lambda: GyroSpec(rate=0.0), "rate"),
    (lambda: AttitudeSpec(delay=-0.01), "delay"),
    (lambda: AttitudeSpec(noise=-0.1), "noise"),
    (lambda: PositionSpec(noise=float("inf")), "noise"),
    (lambda: PositionSpec(delay=float("nan")), "delay"),
    (lambda: FilterOptions(history=-1.0), "history"),
    (lambda: FilterOptions(slip_noise=-1.0), "slip_noise"),
    (lambda: SensorSuite(attitude=()), "attitude"),
    (lambda: Truth(np.array([0.0, 1.0]), np.stack([np.eye(3)] * 2),
                   np.array([[0.0, 0.0], [np.nan, 0.0]])), "xy"),
])  # fmt: skip
def test_bad_input_is_a_value_error_naming_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_bad_filter_input_names_the_argument():
    f = ErrorStateFilter(issue_suite(), 1.0, FilterOptions(), t0=0.0, rotation=np.eye(3),
                         position=(0.0, 0.0), rotation_std=0.01, position_std=1e-3)  # fmt: skip
    with pytest.raises(ValueError, match="rate"):
        f.propagate(0.01, [0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="t1"):
        f.propagate(-1.0, [0.0, 0.0, 0.0])
    f.propagate(0.01, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="rotation"):
        f.update_attitude(0.0, np.full((3, 3), np.inf), 0.01)
    with pytest.raises(ValueError, match="noise"):
        f.update_position(0.0, (0.0, 0.0), -1.0)
    with pytest.raises(ValueError, match="stamp"):
        f.update_position(0.5, (0.0, 0.0), 1e-3)
    with pytest.raises(ValueError, match="radius"):
        ErrorStateFilter(issue_suite(), -1.0, FilterOptions(), t0=0.0, rotation=np.eye(3),
                         position=(0.0, 0.0), rotation_std=0.01, position_std=1e-3)  # fmt: skip
    with pytest.raises(ValueError, match="seed"):
        measure(Truth(np.array([0.0, 1.0]), np.stack([np.eye(3)] * 2), np.zeros((2, 2))),
                issue_suite(), -1)  # fmt: skip


def _campaign_suite(attitude_deg: float, position_m: float) -> SensorSuite:
    """One attitude estimate and motion capture's position at issue 34's campaign levels, each
    at its own rate and 20 ms late, and the MPU-6050-class gyro (0.05 °/s, bias ≤ 0.5 °/s)."""
    return SensorSuite(GyroSpec(rate=200.0),
                       (AttitudeSpec(rate=100.0, delay=0.02, noise=attitude_deg * DEG),),
                       PositionSpec(rate=50.0, delay=0.02, noise=position_m))  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(("attitude_deg", "position_m"), [(0.5, 0.2e-3), (2.5, 1e-3)])
def test_the_accuracy_at_the_campaign_levels(truth, attitude_deg, position_m):
    """At both ends of the campaign's ranges (attitude 0.5-2.5°, position 0.2-1 mm), 3 seeds,
    from the end of the 2 s rest on (the motion and the rest after it), the filter's defaults:

    - the attitude error's RMS is below a quarter of the raw sensor's (measured 1/13-1/16);
    - the position error's RMS below 0.75 × the raw sensor's (measured 0.39-0.69: motion
      capture is already good, the rolling constraint with a real floor's slip density adds
      less);
    - the bias ends within 0.1 °/s of the truth (it starts up to 0.5 °/s off);
    - the mean NEES (8 for a consistent filter) within [2, 10]: neither overconfident nor
      uselessly conservative (measured 3.8-6.9);
    - the tolerance it states (:meth:`AccuracyReport.tolerance`, the 99th percentiles) holds
      on 2 other seeds: at most 3 % of their samples' errors exceed it (1 % expected)."""
    suite = _campaign_suite(attitude_deg, position_m)
    rep = estimator_accuracy(truth, suite, 1.0, range(3), after=2.0)
    assert rep.runs == 3
    assert rep.attitude_rms < 0.25 * rep.raw_attitude_rms, rep
    assert rep.raw_position_rms is not None
    assert rep.position_rms < 0.75 * rep.raw_position_rms, rep
    assert rep.bias_error < 0.1 * DEG, rep.bias_error / DEG
    assert 2.0 <= rep.nees_mean <= 10.0, rep.nees_mean
    tol_att, tol_pos = rep.tolerance()
    other = estimator_accuracy(truth, suite, 1.0, range(10, 12), after=2.0)
    assert np.mean(other.attitude_errors > tol_att) <= 0.03
    assert np.mean(other.position_errors > tol_pos) <= 0.03
    # The raw figures are the specs' (per-axis std × √3, × √2): the comparison is fair.
    assert rep.raw_attitude_rms == pytest.approx(attitude_deg * DEG * math.sqrt(3), rel=0.1)
    assert rep.raw_position_rms == pytest.approx(position_m * math.sqrt(2), rel=0.1)


def test_the_estimator_predicts_between_gyro_samples():
    """``Estimator.update(readings, time)`` at a time between gyro samples gives the estimate
    propagated there with the last rate, as if a gyro sample had ended at that time; the filter
    itself stays at its gyro time."""
    suite = issue_suite()
    w = np.array([0.3, -0.2, 0.5])
    a = Estimator(suite, 1.0, t0=0.0, state=(0.1, 0.2, 0.3, 0.0, 0.0))
    b = Estimator(suite, 1.0, t0=0.0, state=(0.1, 0.2, 0.3, 0.0, 0.0))
    a.update([Reading("gyro", 0.005, w)], 0.005)
    b.update([Reading("gyro", 0.005, w)], 0.005)
    mid = a.update([], 0.0075)
    assert a.time == 0.005 and mid.t == 0.0075
    ref = b.update([Reading("gyro", 0.0075, w)], 0.0075)
    np.testing.assert_allclose(mid.rotation, ref.rotation, atol=1e-14)
    np.testing.assert_allclose(mid.state, ref.state, atol=1e-14)
    np.testing.assert_allclose(mid.error_covariance, ref.error_covariance, atol=1e-16)
    # And it moved: the prediction is not the filter's last estimate.
    assert np.abs(mid.state - a.filter.estimate().state).max() > 1e-4


def test_bad_readings_name_the_problem():
    est = Estimator(issue_suite(), 1.0, t0=0.0, state=np.zeros(5))
    with pytest.raises(ValueError, match="kind"):
        Reading("magnetometer", 0.0, np.zeros(3))
    with pytest.raises(ValueError, match="stamp"):
        Reading("gyro", float("nan"), np.zeros(3))
    with pytest.raises(ValueError, match="sensor 5"):
        est.update([Reading("attitude", 0.0, np.eye(3), sensor=5)], 0.0)
    with pytest.raises(ValueError, match="before"):
        est.update([Reading("gyro", 0.01, np.zeros(3))], 0.005)
    with pytest.raises(ValueError, match="state"):
        Estimator(issue_suite(), 1.0, t0=0.0, state=(0.0, np.inf, 0.0, 0.0, 0.0))
    no_position = SensorSuite(position=None)
    est = Estimator(no_position, 1.0, t0=0.0, state=np.zeros(5))
    with pytest.raises(ValueError, match="no position sensor"):
        est.update([Reading("position", 0.0, np.zeros(2))], 0.0)


@pytest.mark.slow
def test_the_online_sensors_feed_the_estimator_step_by_step(truth):
    """SensorStream sampled at MuJoCo's 0.5 ms steps along the played motion, each step's
    readings handed to Estimator.update: every reading has arrived (stamp + delay ≤ now) and
    none is stamped after the filter's time; each sensor gives its rate; the estimate is as
    good as offline (attitude RMS below a quarter of the raw error, position below 0.75 ×,
    the bias within 0.1 °/s); the same seed gives the same readings."""
    suite = _campaign_suite(2.5, 1e-3)
    dt = 5e-4
    times = np.arange(truth.t[0], truth.t[-1], dt)
    rots, xys = truth.at(times)
    stream = SensorStream(suite, seed=3, t0=times[0])
    est = Estimator(suite, 1.0, t0=times[0], state=(*contact_angles_from_matrix(rots[0]), *xys[0]))
    counts = {"gyro": 0, "attitude": 0, "position": 0}
    delays = {"attitude": suite.attitude[0].delay, "position": suite.position.delay}
    ang, dist, first = [], [], []
    for i, (t, rot, xy) in enumerate(zip(times, rots, xys, strict=True)):
        readings = stream.sample(t, rot, xy)
        if i < 100:
            first += readings
        for r in readings:
            counts[r.kind] += 1
            assert r.stamp + delays.get(r.kind, 0.0) <= t + 1e-9
        e = est.update(readings, t)
        if t >= times[0] + 2.0:  # after the rest, as the offline figures
            ang.append(np.linalg.norm(log_so3(rot @ e.rotation.T)))
            dist.append(np.linalg.norm(xy - e.state[3:]))
    span = times[-1] - times[0]
    for kind, spec in (("gyro", suite.gyro), ("attitude", suite.attitude[0]),
                       ("position", suite.position)):  # fmt: skip
        assert abs(counts[kind] - span * spec.rate) <= spec.rate * 0.03, (kind, counts[kind])
    raw_att, raw_pos = 2.5 * DEG * math.sqrt(3), 1e-3 * math.sqrt(2)
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    assert rms(ang) < 0.25 * raw_att, rms(ang) / DEG
    assert rms(dist) < 0.75 * raw_pos, rms(dist)
    assert np.abs(est.filter.estimate().bias - stream.bias).max() < 0.1 * DEG
    again = SensorStream(suite, seed=3, t0=times[0])
    replay = [r for t, rot, xy in zip(times[:100], rots[:100], xys[:100], strict=True)
              for r in again.sample(t, rot, xy)]  # fmt: skip
    assert len(replay) == len(first) > 0
    for a, b in zip(first, replay, strict=True):
        assert a.kind == b.kind and a.stamp == b.stamp
        np.testing.assert_array_equal(a.value, b.value)
