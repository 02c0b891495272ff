"""``sphere-rotors play``: the output folder, bad input, atomic output, reproducibility, --serve."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sphere_rotors.app.viewer import free_port, rerun_executable
from sphere_rotors.cli import main

from .support import scenario_file, subprocess_env

ALL_FILES = {"plan.json", "plan.csv", "plan.npz", "plan_exact.json", "commands.csv", "trace.npz", "report.json",
             "report.md", "recording.rrd", "run.json"}  # fmt: skip
#: A short motion (a few seconds of simulation) for the tests that need several runs.
SHORT = """\
name = "short"
description = "A short test motion"
start = [0, 0, 0.4, 0.3, 0.2]
goal = [0, 0, 0, 0, 0]

[planner]
eta = 0.6
dT = 1.0
tol = 1e-2
timing = "quintic"

[simulation]
tolerance = 1e-2
fidelity_tolerance = 1e-2
"""
SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "run_scenario.py"
#: Deterministic data files (run.json holds wall-clock timings).
DATA_FILES = ("plan.json", "plan.csv", "report.json", "report.md")


@pytest.fixture(scope="module")
def short(tmp_path_factory) -> Path:
    return scenario_file(tmp_path_factory, SHORT)


@pytest.mark.slow
def test_play_paper_scenario_writes_every_file(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["play", "paper_k2.5", "--out", str(out), "--no-video", "--no-progress"]) == 0
    assert ALL_FILES <= {p.name for p in out.iterdir()}
    assert not (out / "video.mp4").exists()
    plan = json.loads((out / "plan.json").read_text())
    assert plan["converged"] and plan["scenario"] == "paper_k2.5"
    report = json.loads((out / "report.json").read_text())
    assert report["passed"], report["reasons"]
    assert {"final_error", "fidelity_error", "slip_max", "momentum_drift"} <= set(report)
    table = np.load(out / "plan.npz")
    assert table["t"][-1] == pytest.approx(plan["duration"])
    header = (out / "plan.csv").read_text().splitlines()[0].split(",")
    assert header[:6] == ["t [s]", "theta [rad]", "phi [rad]", "psi [rad]", "x [m]", "y [m]"]
    assert dict(table["units"].tolist())["qdot1"] == "rad/s"
    _check_commands(out)
    assert "wrote" in capsys.readouterr().out
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left


def _check_commands(out: Path) -> None:
    """commands.csv holds the executed commands of trace.npz, with units, and its rotor angle
    path is the one MuJoCo's rotors followed (the servo tracks it to a fraction of a mrad)."""
    with np.load(out / "trace.npz") as z:
        trace = {k: z[k] for k in ("t", "command", "rotor_angle", "units")}
    assert dict(trace["units"].tolist())["rotor_angle"].startswith("rad")
    lines = (out / "commands.csv").read_text().splitlines()
    assert lines[0].split(",") == ["t [s]", "qdot_x [rad/s]", "qdot_y [rad/s]", "angle_x [rad]",
                                   "angle_y [rad]", "ctrl_x [rad/s]", "ctrl_y [rad/s]",
                                   "setpoint_x [rad]", "setpoint_y [rad]"]  # fmt: skip
    cmd = np.loadtxt(lines[1:], delimiter=",")
    n = cmd.shape[0]
    assert n == trace["t"].shape[0] - 1  # one row per control step
    np.testing.assert_array_equal(cmd[:, 0], trace["t"][:n])
    np.testing.assert_array_equal(cmd[:, 1:3], trace["command"][:n])
    measured = trace["rotor_angle"][:n]
    assert np.ptp(measured, axis=0).min() > 10.0  # the rotors turn many times: not a trivial match
    assert np.abs(cmd[:, 3:5] - measured).max() < 1e-3
    # The servo set-point leads the angle (feed-forward): it is not what the rotors follow.
    assert np.abs(cmd[:, 7:9] - measured).max() > 1e-2


def test_unknown_scenario_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "nothing"
    assert main(["play", "no_such_scenario", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "no_such_scenario" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bad", [["--size", "640by480"], ["--fps", "0"], ["--timelapse", "-2"]])
def test_bad_options_exit_2(tmp_path, bad, capsys):
    with pytest.raises(SystemExit) as e:
        main(["play", "paper_k2.5", "--out", str(tmp_path / "x"), *bad])
    assert e.value.code == 2
    assert "error:" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_failing_run_leaves_no_half_written_files(tmp_path, short, monkeypatch, capsys):
    import sphere_rotors.app.play as play

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(play, "write_recording", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        main(["play", str(short), "--out", str(tmp_path / "run"), "--no-video", "--no-progress"])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_same_scenario_gives_the_same_data(tmp_path, short):
    outs = [tmp_path / "a", tmp_path / "b"]
    for out in outs:
        assert main(["play", str(short), "--out", str(out), "--no-video", "--no-progress"]) == 0
    for name in DATA_FILES:
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name
    a, b = np.load(outs[0] / "trace.npz"), np.load(outs[1] / "trace.npz")
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    exe = rerun_executable()
    if exe is not None:
        cmp = subprocess.run([*exe, "rrd", "compare", *(str(o / "recording.rrd") for o in outs)],
                             capture_output=True)  # fmt: skip
        assert cmp.returncode == 0, cmp.stderr.decode()[-2000:]


def _listeners(port: int) -> set[str]:
    """Local addresses (hex, as in /proc/net/tcp*) listening on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            addr, p = cols[1].split(":")
            if int(p, 16) == port and cols[3] == "0A":  # LISTEN
                found.add(addr)
    return found


LOOPBACK_V4 = "0100007F"
LOOPBACK_V6 = "00000000000000000000000001000000"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc/net/tcp")
def test_serve_binds_loopback_only_and_stops_with_the_script(tmp_path, short):
    if rerun_executable() is None:
        pytest.skip("the Rerun viewer binary (rerun) is not installed")
    web, grpc = free_port(), free_port()
    cmd = [sys.executable, str(SCRIPT), str(short), "--out",
           str(tmp_path / "served"), "--no-video", "--no-progress", "--serve",
           "--serve-seconds", "4", "--web-port", str(web), "--grpc-port", str(grpc)]  # fmt: skip
    proc = subprocess.Popen(
        cmd, env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    try:
        deadline = time.monotonic() + 90
        seen: dict[int, set[str]] = {}
        while time.monotonic() < deadline and proc.poll() is None:
            for port in (web, grpc):
                if _listeners(port):
                    seen[port] = _listeners(port)
            if len(seen) == 2:
                break
            time.sleep(0.1)
        assert len(seen) == 2, f"viewer never listened on {web} and {grpc}: {seen}"
        for port, addrs in seen.items():
            assert addrs <= {LOOPBACK_V4, LOOPBACK_V6}, f"port {port} bound to {addrs}"
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out.decode()[-2000:]
    assert b"127.0.0.1" in out and b"web viewer stopped" in out
    assert b"may take up to a minute to load" in out and b"--native" in out
    time.sleep(0.5)
    assert not _listeners(web) and not _listeners(grpc), "the server outlived the script"
    # And no viewer process of this run is left.
    rrd = str(tmp_path / "served")
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmdline = (d / "cmdline").read_bytes().decode(errors="replace")
            except OSError:
                continue
            assert not ("--serve-web" in cmdline and rrd in cmdline), f"viewer {d.name} left"


@pytest.mark.slow
def test_run_scenario_script_is_a_thin_wrapper(tmp_path):
    res = subprocess.run([sys.executable, str(SCRIPT), "nope", "--out", str(tmp_path / "x")],
                         env=subprocess_env(), capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 2 and res.stderr.startswith("error: ")
    assert "Traceback" not in res.stderr and list(tmp_path.iterdir()) == []
