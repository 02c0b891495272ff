"""The MJCF model compiles and steps cleanly, its inertias realise the reduced model, it rolls."""

from __future__ import annotations

import functools

import mujoco
import numpy as np
import pytest

from sphere_rotors.planning.params import RobotParams
from sphere_rotors.simulation import mjcf
from sphere_rotors.simulation.robot import SimRobot

#: Composite inertia with rotors locked: relative deviation from isotropic.
ISOTROPY_TOL = 1e-9
#: |COM - centre| [m].
COM_TOL = 1e-12
#: Requested vs obtained k and c.
RATIO_TOL = 1e-9
#: Rolling run against the reduced model driven by the command: centre position [m] at the end.
ROLL_POSITION_TOL = 1e-4
#: World angular velocity [rad/s] against the reduced model evaluated at MuJoCo's own orientation
#: and rotor speeds (isolates the dynamics from the actuator lag).
ROLL_ANGVEL_TOL = 1e-5
#: |z - R| [m] during smooth manoeuvres (4e-7 m at rest, 4.7e-6 m while settling from the key).
CONTACT_TOL = 1e-5
#: Horizontal slip speed of the contact point [m/s].
SLIP_TOL = 1e-5

SEED = 20140801

VARIANTS = {
    "default": {},
    "k2.5": {"k": 2.5},
    "k10": {"k": 10.0},
    "c0.05": {"c": 0.05},
    "R0.2_k4_c0.03": {"R": 0.2, "k": 4.0, "c": 0.03},
    "velocity": {"actuator": "velocity"},
}


@functools.cache
def _cached(items: tuple) -> mujoco.MjModel:
    return mjcf.compile_model(mjcf.robot_spec(**dict(items)))


def _model(**kwargs: float | str) -> mujoco.MjModel:
    return _cached(tuple(sorted(kwargs.items())))


def test_scene_files_compile() -> None:
    for path in (mjcf.SCENE_XML, mjcf.ROBOT_XML):
        model = mjcf.compile_model(mjcf.load_spec(path))
        assert model.nu == 2
        assert model.nkey == 1


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_steps_under_random_commands_without_warnings(name: str) -> None:
    """Random steps of up to 100 rad/s saturate the motors (stress test): no warning, finite."""
    model = _model(**VARIANTS[name])
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    rng = np.random.default_rng(SEED)
    steps_per_hold = round(0.1 / model.opt.timestep)
    for _ in range(20):  # 2 s
        data.ctrl[:] = rng.uniform(-50.0, 50.0, size=model.nu)
        mujoco.mj_step(model, data, nstep=steps_per_hold)
    for i in range(len(data.warning)):
        assert data.warning[i].number == 0, f"{name}: {mujoco.mjtWarning(i).name}"
    assert np.all(np.isfinite(data.qpos))
    assert np.all(np.isfinite(data.qvel))


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_stays_in_contact_under_smooth_random_commands(name: str) -> None:
    """Quintic blends between random set-points in +-30 rad/s every 0.5 s: no bounce."""
    model = _model(**VARIANTS[name])
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    rng = np.random.default_rng(SEED)
    R = mjcf.params_from_model(model).R
    z = SimRobot.from_model(model).free_qpos + 2
    dt = model.opt.timestep
    points = np.vstack([np.zeros(2), rng.uniform(-30.0, 30.0, size=(4, 2))])
    worst = 0.0
    for i in range(round(2.0 / dt)):
        t = i * dt
        j = min(int(t / 0.5), 3)
        blend = _quintic((t - 0.5 * j) / 0.5)
        data.ctrl[:] = points[j] + blend * (points[j + 1] - points[j])
        mujoco.mj_step(model, data)
        worst = max(worst, abs(data.qpos[z] - R))
    for i in range(len(data.warning)):
        assert data.warning[i].number == 0, f"{name}: {mujoco.mjtWarning(i).name}"
    assert worst < CONTACT_TOL


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_composite_inertia_is_isotropic_with_com_at_centre(name: str) -> None:
    params = mjcf.params_from_model(_model(**VARIANTS[name]))
    assert params.inertia_anisotropy < ISOTROPY_TOL
    assert params.com_offset < COM_TOL
    assert params.Jxx == pytest.approx(params.Jzz + params.M * params.R**2, rel=1e-14)


def test_default_model_numbers() -> None:
    params = mjcf.params_from_model(mjcf.compile_model(mjcf.load_spec()))
    # README steps 1-6.
    assert params.M == pytest.approx(7.0, rel=1e-12)
    assert params.Jzz == pytest.approx(2.0575333333333, rel=1e-10)
    assert params.Jr == pytest.approx(0.245, rel=1e-12)
    assert 4.0 <= params.k <= 6.0
    assert params.physically_possible, params.note


@pytest.mark.parametrize(
    ("kwargs", "k", "c"),
    [
        ({"k": 2.5}, 2.5, None),
        ({"k": 10.0}, 10.0, None),
        ({"c": 0.05}, None, 0.05),
        ({"k": 10.0, "c": 0.01}, 10.0, 0.01),
        ({"R": 0.2, "k": 4.0, "c": 0.03}, 4.0, 0.03),
    ],
)
def test_variants_have_requested_ratios(kwargs: dict, k: float | None, c: float | None) -> None:
    params = mjcf.params_from_model(_model(**kwargs))
    if k is not None:
        assert params.k == pytest.approx(k, rel=RATIO_TOL)
    if c is not None:
        assert params.c == pytest.approx(c, rel=RATIO_TOL)
    assert params.M == pytest.approx(7.0, rel=1e-12)
    if "R" in kwargs:
        assert params.R == pytest.approx(kwargs["R"], rel=1e-12)


def test_radius_scaling_keeps_ratios() -> None:
    base = mjcf.params_from_model(_model())
    small = mjcf.params_from_model(_model(R=0.2))
    assert small.k == pytest.approx(base.k, rel=RATIO_TOL)
    assert small.c == pytest.approx(base.c, rel=RATIO_TOL)


def test_thin_shell_limit_is_flagged_not_physically_possible() -> None:
    params = mjcf.params_from_model(_model(k=2.5))
    assert not params.physically_possible
    assert "shell" in params.note  # the shell's mass would have to lie outside the sphere
    assert mjcf.params_from_model(_model(k=10.0)).physically_possible


def test_to_robot_params() -> None:
    params = mjcf.params_from_model(_model())
    robot = params.to_robot_params()
    assert isinstance(robot, RobotParams)
    assert (robot.R, robot.k, robot.c, robot.Jr) == (params.R, params.k, params.c, params.Jr)


def test_robot_addresses_limits_and_gains() -> None:
    robot = SimRobot.from_model(_model())
    assert robot.actuator_ids == (0, 1)
    assert (robot.free_qpos, robot.free_dof) == (0, 0)
    assert robot.rotor_qpos.tolist() == [[7, 8], [9, 10]]
    assert robot.rotor_dof.tolist() == [[6, 7], [8, 9]]
    assert robot.ctrl_limit == 200.0
    # forcerange: half the no-slip torque mu g Jxx / R (README step 8).
    assert robot.force_limit == pytest.approx(0.5 * robot.mu * 9.81 * robot.physical.Jxx / robot.R)
    # kv / kp = 2 zeta / w and Jr / kp = 1 / w^2 for w = 300 rad/s, zeta = 0.7.
    assert robot.servo_lead == pytest.approx((2 * 0.7 / 300.0, 1.0 / 300.0**2))
    assert abs(robot.rest_height - robot.R) < 1e-5


def _quintic(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _command(t: float) -> np.ndarray:
    """Pair x ramps to 20 rad/s in 0.5 s; pair y to -15 rad/s from 0.25 s; both down at 1.5 s."""
    up_x, up_y = _quintic(t / 0.5), _quintic((t - 0.25) / 0.5)
    down = 1.0 - _quintic((t - 1.5) / 0.5)
    return np.array([20.0 * up_x * down, -15.0 * up_y * down])


def test_rolling_matches_reduced_model() -> None:
    """omega = -c diag(1, 1, k)(u1 n1 + u2 n2) (world), centre velocity = R (omega_y, -omega_x)."""
    model = _model()
    params = mjcf.params_from_model(model)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_step(model, data, nstep=200)  # settle into contact
    robot = SimRobot.from_model(model)
    shell, dof = robot.free_qpos, robot.free_dof
    act = robot.actuator_ids
    quat = data.qpos[shell + 3 : shell + 7].copy()
    xy = data.qpos[shell : shell + 2].copy()
    weights = -params.c * np.array([1.0, 1.0, params.k])
    dt = model.opt.timestep
    mat = np.zeros(9)

    def omega(q: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mujoco.mju_quat2Mat(mat, q)
        rot = mat.reshape(3, 3).copy()
        return weights * (u[0] * rot[:, 0] + u[1] * rot[:, 1]), rot

    slip = 0.0
    w_err = 0.0
    rotor_dofs = list(robot.rotor_dof[:, 0])
    for i in range(round(2.5 / dt)):
        u = _command(i * dt)
        data.ctrl[list(act)] = u
        # Reduced model, midpoint rule on the same zero-order-hold command.
        w0, rot0 = omega(quat, u)
        mid = quat.copy()
        mujoco.mju_quatIntegrate(mid, rot0.T @ w0, dt / 2)
        w_ref, rot_mid = omega(mid, u)
        mujoco.mju_quatIntegrate(quat, rot_mid.T @ w_ref, dt)
        xy += dt * params.R * np.array([w_ref[1], -w_ref[0]])
        mujoco.mj_step(model, data)
        w = data.xmat[model.body("shell").id].reshape(3, 3) @ data.qvel[dof + 3 : dof + 6]
        contact = data.qvel[dof : dof + 2] - np.cross(w, [0.0, 0.0, params.R])[:2]
        slip = max(slip, float(np.linalg.norm(contact)))
        w_pred, _ = omega(data.qpos[shell + 3 : shell + 7], data.qvel[rotor_dofs])
        w_err = max(w_err, float(np.linalg.norm(w - w_pred)))
    travelled = np.linalg.norm(data.qpos[shell : shell + 2])
    assert travelled > 0.1  # it really rolled
    assert np.linalg.norm(data.qpos[shell : shell + 2] - xy) < ROLL_POSITION_TOL
    assert w_err < ROLL_ANGVEL_TOL
    assert slip < SLIP_TOL
    err = np.zeros(3)
    mujoco.mju_subQuat(err, data.qpos[shell + 3 : shell + 7], quat)
    assert np.linalg.norm(err) < ROLL_POSITION_TOL / params.R


def test_broken_model_file_raises_model_error_naming_it(tmp_path) -> None:
    bad = tmp_path / "broken_robot.xml"
    bad.write_text(
        '<mujoco><worldbody><body name="b"><joint name="j"/><geom size="0.1"/></body>'
        '</worldbody><actuator><motor joint="missing_joint"/></actuator></mujoco>'
    )
    spec = mjcf.load_spec(bad)
    with pytest.raises(mjcf.ModelError, match=r"broken_robot\.xml"):
        mjcf.compile_model(spec)
    unparsable = tmp_path / "not_xml.xml"
    unparsable.write_text("<mujoco><worldbody>")
    with pytest.raises(mjcf.ModelError, match=r"not_xml\.xml"):
        mjcf.load_spec(unparsable)
    with pytest.raises(mjcf.ModelError, match=r"missing\.xml"):
        mjcf.load_spec(tmp_path / "missing.xml")


def test_bad_arguments_raise_value_error() -> None:
    with pytest.raises(ValueError, match="k must"):
        mjcf.robot_spec(k=0.5)
    with pytest.raises(ValueError, match="actuator"):
        mjcf.robot_spec(actuator="torque")
    with pytest.raises(ValueError, match="c must"):
        mjcf.robot_spec(c=-1.0)
