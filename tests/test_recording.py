"""The Rerun recording: expected entities, logged data equal to the trace, deterministic, valid."""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from sphere_rotors.app.recording import (
    PART_COLOURS,
    coloured_strips,
    decimation_indices,
    join_strips,
    piece_kinds,
    plane_path,
    sphere_path,
    write_recording,
    xyzw_from_wxyz,
)
from sphere_rotors.app.viewer import rerun_executable
from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.planner import plan_motion
from sphere_rotors.simulation.pipeline import planner_params
from sphere_rotors.simulation.robot import RobotGeometry
from sphere_rotors.simulation.trace import Trace

from .support import trace_from_plan

#: Rerun stores positions as float32.
F32_TOL = 1e-5
SEED = 7
EXPECTED_ENTITIES = {
    "/description", "/world/floor", "/world/shell", "/world/shell/body",
    "/world/shell/rotor_x", "/world/shell/rotor_y", "/world/shell/rotor_x/wheels",
    "/world/shell/rotor_y/wheels", "/world/plane/path/planned", "/world/plane/path/simulated",
    "/world/plane/contact", "/sphere/shell", "/sphere/singular_circle", "/sphere/path/planned",
    "/sphere/path/simulated", "/sphere/contact",
    *{f"/plots/state/{n}/{w}" for n in ("theta", "phi", "psi", "x", "y")
      for w in ("planned", "simulated")},
    *{f"/plots/rotor_speed/{p}/{w}" for p in "xy" for w in ("commanded", "measured")},
    "/plots/realisability/error_to_plan", "/plots/convergence/heading",
    "/plots/convergence/position",
}  # fmt: skip


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper_k2.5")


@pytest.fixture(scope="module")
def trace(scenario) -> Trace:
    """A synthetic trace of the paper's plan, with the 'simulated' state perturbed off the plan
    (so planned and simulated columns cannot be confused)."""
    plan = plan_motion(
        scenario.start, scenario.goal, planner_params(scenario), scenario.planner
    ).plan
    tr = trace_from_plan(plan, dt=0.02)
    rng = np.random.default_rng(SEED)
    state = tr.state + 1e-3 * rng.standard_normal(tr.state.shape)
    speed = tr.rotor_speed + 1e-2 * rng.standard_normal(tr.rotor_speed.shape)
    return dataclasses.replace(tr, state=state, rotor_speed=speed)


def _write(path: Path, trace: Trace, scenario) -> Path:
    err = np.abs(trace.state - trace.planned).max(axis=1)
    return write_recording(
        path, trace, name=scenario.name, geometry=RobotGeometry.default(1.0), scenario=scenario,
        goal=scenario.goal,
        measures={"error_to_plan": (trace.t, err)},
    )  # fmt: skip


@pytest.fixture(scope="module")
def rrd(tmp_path_factory, trace, scenario) -> Path:
    return _write(tmp_path_factory.mktemp("rec") / "a.rrd", trace, scenario)


def _batches(path: Path, entity: str):
    for ch in RrdReader(path).stream().filter(content=entity):
        rb = ch.to_record_batch()
        if rb.schema.metadata[b"rerun:entity_path"].decode() == entity:
            yield rb


def _static(path: Path, entity: str, component: str):
    for rb in _batches(path, entity):
        if component in rb.schema.names and "sim_time" not in rb.schema.names:
            return rb.column(component)[rb.num_rows - 1].as_py()
    raise AssertionError(f"{entity} has no static {component}")


def _temporal(path: Path, entity: str, component: str) -> tuple[np.ndarray, np.ndarray]:
    """(sim_time [s], values) of a temporal component, sorted by time."""
    ts, vs = [], []
    for rb in _batches(path, entity):
        if component in rb.schema.names and "sim_time" in rb.schema.names:
            ts.append(rb.column("sim_time").cast("int64").to_numpy() * 1e-9)
            vs += [np.asarray(v) for v in rb.column(component).to_pylist()]
    assert ts, f"{entity} has no temporal {component}"
    t = np.concatenate(ts)
    order = np.argsort(t, kind="stable")
    return t[order], np.asarray(vs)[order]


def test_recording_has_the_expected_entities_and_a_blueprint(rrd):
    reader = RrdReader(rrd)
    entities = {
        ch.to_record_batch().schema.metadata[b"rerun:entity_path"].decode()
        for ch in reader.stream()
    }
    assert EXPECTED_ENTITIES <= entities, sorted(EXPECTED_ENTITIES - entities)
    assert reader.blueprints(), "no default blueprint in the file"
    assert reader.recordings()[0].application_id == "sphere_rotors"


def test_logged_paths_are_the_trace_complete(rrd, trace):
    R = 1.0
    for entity, expected in (
        ("/world/plane/path/simulated", plane_path(trace.state)),
        ("/world/plane/path/planned", plane_path(trace.planned)),
        ("/sphere/path/simulated", sphere_path(trace.state, R)),
        ("/sphere/path/planned", sphere_path(trace.planned, R)),
    ):
        strips = _static(rrd, entity, "LineStrips3D:strips")
        got = join_strips(strips)
        assert got.shape == expected.shape, entity
        np.testing.assert_allclose(got, expected, atol=F32_TOL, err_msg=entity)


def test_paths_are_coloured_by_manoeuvre_part(rrd, trace):
    strips = _static(rrd, "/world/plane/path/simulated", "LineStrips3D:strips")
    colours = _static(rrd, "/world/plane/path/simulated", "LineStrips3D:colors")
    labels = _static(rrd, "/world/plane/path/simulated", "LineStrips3D:labels")
    assert len(strips) == len(colours) == len(labels)
    assert {"heading", "position_a", "position_b"} <= set(labels)
    for c, kind in zip(colours, labels, strict=True):
        r, g, b = PART_COLOURS[kind]
        assert c == (r << 24) | (g << 16) | (b << 8) | 255, kind
    # Strip boundaries are where the piece changes.
    kinds = piece_kinds(trace)
    _, _, lab = coloured_strips(plane_path(trace.state), kinds, trace.segment * 8 + trace.piece)
    assert lab == labels


def test_animation_and_series_match_the_trace(rrd, trace):
    ia = decimation_indices(trace.t, 30.0)
    t, trans = _temporal(rrd, "/world/shell", "Transform3D:translation")
    np.testing.assert_allclose(t, trace.t[ia], atol=1e-9)
    np.testing.assert_allclose(trans[:, 0], trace.pos[ia], atol=F32_TOL)
    _, quat = _temporal(rrd, "/world/shell", "Transform3D:quaternion")
    np.testing.assert_allclose(quat[:, 0], xyzw_from_wxyz(trace.quat[ia]), atol=F32_TOL)
    assert np.diff(t).max() <= 1.0 / 30.0 + 0.02 + 1e-9  # ~30 Hz (trace step 0.02 s)

    ip = decimation_indices(trace.t, 100.0)
    for j, name in enumerate(("theta", "phi", "psi", "x", "y")):
        ts, sim = _temporal(rrd, f"/plots/state/{name}/simulated", "Scalars:scalars")
        _, plan = _temporal(rrd, f"/plots/state/{name}/planned", "Scalars:scalars")
        np.testing.assert_allclose(ts, trace.t[ip], atol=1e-9)
        np.testing.assert_allclose(sim[:, 0], trace.state[ip, j], atol=1e-12)
        np.testing.assert_allclose(plan[:, 0], trace.planned[ip, j], atol=1e-12)
    _, meas = _temporal(rrd, "/plots/rotor_speed/y/measured", "Scalars:scalars")
    np.testing.assert_allclose(meas[:, 0], trace.rotor_speed[ip, 1], atol=1e-12)


def test_singular_circle_is_the_shell_equator(rrd):
    (circle,) = _static(rrd, "/sphere/singular_circle", "LineStrips3D:strips")
    c = np.asarray(circle)
    np.testing.assert_allclose(c[:, 2], 0.0, atol=F32_TOL)
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1.0, atol=F32_TOL)


def _rerun() -> list[str]:
    exe = rerun_executable()
    if exe is None:
        pytest.skip("the rerun CLI is not installed")
    return exe


def test_same_scenario_gives_identical_recording_data(tmp_path, rrd, trace, scenario):
    exe = _rerun()
    again = _write(tmp_path / "b.rrd", trace, scenario)
    same = subprocess.run([*exe, "rrd", "compare", str(rrd), str(again)], capture_output=True)
    assert same.returncode == 0, same.stderr.decode()[-2000:]
    # ...and the comparison does see a change of the data.
    moved = dataclasses.replace(trace, state=trace.state + 1e-2)
    other = _write(tmp_path / "c.rrd", moved, scenario)
    diff = subprocess.run([*exe, "rrd", "compare", str(rrd), str(other)], capture_output=True)
    assert diff.returncode != 0


def test_rrd_verify_accepts_the_file(rrd):
    exe = _rerun()
    res = subprocess.run([*exe, "rrd", "verify", str(rrd)], capture_output=True)
    assert res.returncode == 0, res.stderr.decode()[-2000:]


def test_helpers_round_trip():
    pts = np.arange(30, dtype=float).reshape(10, 3)
    kinds = np.array(["heading"] * 4 + ["position_a"] * 3 + ["position_b"] * 3)
    strips, colours, labels = coloured_strips(pts, kinds)
    assert labels == ["heading", "position_a", "position_b"]
    assert colours[1] == PART_COLOURS["position_a"]
    np.testing.assert_array_equal(join_strips(strips), pts)
    t = np.linspace(0.0, 1.0, 1001)
    idx = decimation_indices(t, 30.0)
    assert idx[0] == 0 and idx[-1] == 1000 and len(idx) == 31


def test_convergence_shows_on_the_opening_timeline_and_measures_on_a_log_scale(
    tmp_path, trace, scenario
):
    """The convergence series is on ``sim_time`` too (the timeline the viewer opens on), one
    point per steering iteration at its end: log₁₀ of the planner's error after it; a
    realisability measure is log₁₀ of its series, its gate a line at log₁₀ of the report's."""
    result = plan_motion(scenario.start, scenario.goal, planner_params(scenario), scenario.planner)
    summary = result.to_dict()
    err = np.abs(trace.state - trace.planned).max(axis=1)
    rrd = write_recording(
        tmp_path / "conv.rrd", trace, name=scenario.name, geometry=RobotGeometry.default(1.0),
        scenario=scenario, goal=scenario.goal, plan_summary=summary,
        report={"run_tolerance": 0.01}, measures={"error_to_plan": (trace.t, err)},
    )  # fmt: skip
    seg = np.asarray(trace.segment)
    ends = np.asarray(trace.t)[np.flatnonzero(np.r_[seg[1:] != seg[:-1], True])]
    parts = np.asarray(trace.segment_part).astype(str)
    for part in ("heading", "position"):
        (expected,) = [p["errors"] for p in summary["parts"] if p["name"] == part]
        t, logv = _temporal(rrd, f"/plots/convergence/{part}", "Scalars:scalars")
        assert len(t) == len(expected) == int((parts == part).sum()) > 3
        np.testing.assert_allclose(logv[:, 0], np.log10(expected), atol=1e-12)
        np.testing.assert_allclose(t, ends[parts == part], atol=1e-9)
        # Each iteration's error is the distance left after it: it falls to the tolerance.
        assert expected[-1] <= scenario.planner.tol < expected[0]
    ip = decimation_indices(trace.t, 100.0)
    t, logv = _temporal(rrd, "/plots/realisability/error_to_plan", "Scalars:scalars")
    np.testing.assert_allclose(logv[:, 0], np.log10(err[ip]), atol=1e-12)
    _, gate = _temporal(rrd, "/plots/realisability/error_to_plan/gate", "Scalars:scalars")
    np.testing.assert_allclose(gate[:, 0], -2.0, atol=1e-12)
    names = _static(rrd, "/plots/realisability/error_to_plan", "SeriesLines:names")
    assert names == ["log₁₀ error to plan, largest coordinate [rad or m]"]
