"""Data safety and bad input, one test per finding of the reliability audit (issue 8): results are
all or nothing, paths come only from --out or a sanitised name, what can be checked is checked
before the work, and bad input is a message with exit code 2, never a traceback."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import sphere_rotors.app.play as play
from sphere_rotors.app.outputs import MANIFEST, PREVIOUS
from sphere_rotors.app.scenario_files import (
    ScenarioError,
    folder_name,
    load_scenario,
    parse_scenario,
)
from sphere_rotors.app.viewer import free_port, port_open, rerun_executable
from sphere_rotors.cli import main
from sphere_rotors.planning.planner import PlannerOptions, plan_motion

from .support import strict_json, subprocess_env

#: 10-second scenarios of the audit (start (0, 0, 0.2, 0.1, 0.1) and (0, 0, −0.3, −0.2, 0.15) to 0).
SHORT = """name = "{name}"
start = [0, 0, {psi}, {x}, {y}]
goal = [0, 0, 0, 0, 0]
[planner]
tol = 1e-2
[simulation]
tolerance = 1e-2
fidelity_tolerance = 1e-2
"""
QUICK = ["--no-video", "--no-progress"]


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("scenarios")
    return {
        "short": _write(d / "short.toml", SHORT.format(name="short", psi=0.2, x=0.1, y=0.1)),
        "short2": _write(d / "short2.toml", SHORT.format(name="short2", psi=-0.3, x=-0.2, y=0.15)),
    }


def _strict_json(path: Path):
    return strict_json(path.read_text(encoding="utf-8"), path.name)


def _chattr(flag: str, path: Path) -> bool:
    exe = shutil.which("chattr")
    return bool(exe) and subprocess.run([exe, flag, str(path)], capture_output=True).returncode == 0


def _no_staging(folder: Path) -> None:
    left = [p.name for p in folder.iterdir() if p.name.endswith((".staging", ".old"))]
    assert not left, left


@pytest.fixture
def no_pipeline(monkeypatch):
    """Fail loudly if the work starts (for checks that must come before it)."""

    def refuse(*args, **kwargs):
        raise AssertionError("the pipeline ran although the input was bad")

    monkeypatch.setattr(play, "run_pipeline", refuse)
    import sphere_rotors.batch.validation as validation

    monkeypatch.setattr(validation, "run_validation", refuse)


# 1. A failed write leaves the previous complete result; validate keeps its old report.


@pytest.mark.slow
def test_1_a_failed_commit_keeps_the_previous_run(tmp_path, scenarios, monkeypatch, capsys):
    out = tmp_path / "mix"
    assert main(["play", str(scenarios["short"]), "--out", str(out), *QUICK]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    real = os.replace

    def failing(src, dst):
        if str(src).endswith(".staging"):
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    capsys.readouterr()
    # a message and exit code 1, no traceback (issue 19, item 12)
    assert main(["play", str(scenarios["short2"]), "--out", str(out), *QUICK]) == 1
    assert f"error: {out}: No space left on device" in capsys.readouterr().err
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    _no_staging(tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["play", "validate"])
def test_1_a_read_only_file_in_the_way_mixes_nothing(tmp_path, scenarios, command, capsys):
    out = tmp_path / "v"
    extra = QUICK if command == "play" else []
    assert main([command, str(scenarios["short"]), "--out", str(out), *extra]) == 0
    locked = out / ("report.json" if command == "play" else "validation.md")
    if not _chattr("+i", locked):
        pytest.skip("chattr +i is not available here")
    try:
        assert main([command, str(scenarios["short2"]), "--out", str(out), *extra]) == 0
        names = {p.name for p in out.iterdir()}
        if command == "play":
            assert _strict_json(out / "report.json")["scenario"] == "short2"
            assert _strict_json(out / "plan.json")["scenario"] == "short2"
        else:
            assert [s["name"] for s in _strict_json(out / "validation.json")["scenarios"]] == [
                "short2"
            ]
        assert MANIFEST in names and PREVIOUS in names
        # The run it replaced is kept whole, in .previous.
        assert (out / PREVIOUS / locked.name).is_file()
        _no_staging(tmp_path)
    finally:
        for p in tmp_path.rglob(locked.name):
            _chattr("-i", p)


# 2. A scenario's name never decides where files go.


@pytest.mark.parametrize("name", ["../../escaped", "/tmp/absolute_escape", "..", ".", "a/b",
                                  "x" * 300, "tab\there"])  # fmt: skip
def test_2_a_name_that_is_a_path_is_rejected(tmp_path, name, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = _write(tmp_path / "named.toml", SHORT.format(name=name, psi=0.2, x=0.1, y=0.1))
    assert main(["play", str(path), *QUICK]) == 2
    assert "name" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["named.toml"]


def test_2_the_default_folder_is_a_sanitised_name():
    assert folder_name("paper_k2.5") == "paper_k2.5"
    assert folder_name("my run (k = 4)") == "my_run__k___4_"
    assert folder_name("..hidden") == "hidden"
    assert "/" not in folder_name("a\\b") and folder_name("...") == "scenario"


# 3. A re-run replaces the run whole: nothing lost, nothing mixed.


@pytest.mark.slow
def test_3_a_rerun_keeps_the_earlier_video_and_mixes_nothing(tmp_path, scenarios, capsys):
    out = tmp_path / "run"
    video = ["--fps", "2", "--size", "64x48", "--no-progress"]
    assert main(["play", str(scenarios["short"]), "--out", str(out), *video]) == 0
    assert (out / "video.mp4").is_file()
    closed = _write(tmp_path / "closed.toml",
                    SHORT.format(name="closed", psi=0.2, x=0.1, y=0.1)
                    + "closed_loop = true\ntime_scale = 3.0\n")  # fmt: skip
    assert main(["play", str(closed), "--out", str(out), *QUICK]) == 0
    assert (out / "trace_closed_loop.npz").is_file() and not (out / "video.mp4").exists()
    assert (out / PREVIOUS / "video.mp4").is_file()  # --no-video destroyed nothing
    assert main(["play", str(scenarios["short2"]), "--out", str(out), *QUICK]) == 0
    top = {p.name for p in out.iterdir()}
    assert "trace_closed_loop.npz" not in top and "video.mp4" not in top  # nothing lingers
    assert (out / PREVIOUS / "trace_closed_loop.npz").is_file()
    assert not (out / PREVIOUS / PREVIOUS).exists()  # one generation is kept
    manifest = _strict_json(out / MANIFEST)["files"]
    assert set(manifest) == top - {MANIFEST, PREVIOUS}


def test_3_files_the_project_did_not_write_are_never_replaced(tmp_path, scenarios, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    assert main(["play", str(scenarios["short"]), "--out", str(out), *QUICK]) == 2
    assert "did not write" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


# 4. Bad --out and --save are found before the simulation.


@pytest.mark.parametrize(
    "args",
    [
        ["validate", "{short}", "--out", "{file}"],
        ["play", "{short}", "--out", "{file}/sub"],
        ["play", "{short}", "--out", "/proc/sphere_rotors_test/run"],
        ["play", "{short}", "--out", "{tmp}/ok", "--save", "{file}/x.rrd"],
        ["play", "{short}", "--out", "{tmp}/ok", "--save", "{tmp}/dir.rrd"],
        ["validate", "{short}", "--out", "/proc/sphere_rotors_test"],
    ],
)
def test_4_bad_output_paths_are_found_before_the_work(tmp_path, scenarios, args, no_pipeline,
                                                      capsys):  # fmt: skip
    file = _write(tmp_path / "a_file", "x")
    (tmp_path / "dir.rrd").mkdir()
    argv = [a.format(short=scenarios["short"], file=file, tmp=tmp_path) for a in args]
    assert main([*argv, *(QUICK if argv[0] == "play" else [])]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    _no_staging(tmp_path)


def test_4_an_unwritable_working_directory_is_found_before_the_work(scenarios, no_pipeline,
                                                                    monkeypatch, capsys):  # fmt: skip
    monkeypatch.chdir("/proc")
    assert main(["play", str(scenarios["short"]), *QUICK]) == 2
    assert "cannot write" in capsys.readouterr().err


# 5. Signals: no staging folder left; the web viewer dies with its parent, even on SIGKILL.


@pytest.mark.slow
def test_5_sigterm_during_rendering_leaves_no_staging_folder(tmp_path, scenarios):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "sphere_rotors", "play", str(scenarios["short"]), "--out",
           str(out), "--no-progress", "--fps", "30", "--timelapse", "0.5"]  # fmt: skip
    proc = subprocess.Popen(
        cmd, env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            stages = [p for p in tmp_path.iterdir() if p.name.endswith(".staging")]
            if stages and (stages[0] / "recording.rrd").exists():  # the video comes next
                time.sleep(1.0)
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before rendering"
        proc.send_signal(signal.SIGTERM)
        output, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, output.decode()[-2000:]
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no staging, no half a run


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_5_sigkill_of_play_serve_stops_the_web_viewer(tmp_path, scenarios):
    if rerun_executable() is None:
        pytest.skip("the Rerun viewer binary is not installed")
    web, grpc = free_port(), free_port()
    cmd = [sys.executable, "-m", "sphere_rotors", "play", str(scenarios["short"]), "--out",
           str(tmp_path / "served"), *QUICK, "--serve", "--web-port", str(web), "--grpc-port",
           str(grpc)]  # fmt: skip
    proc = subprocess.Popen(
        cmd, env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not port_open("127.0.0.1", web):
            assert proc.poll() is None, "play exited before serving"
            time.sleep(0.1)
        assert port_open("127.0.0.1", web)
    finally:
        proc.kill()
        proc.wait()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and (port_open("127.0.0.1", web)
                                           or port_open("127.0.0.1", grpc)):  # fmt: skip
        time.sleep(0.1)
    assert not port_open("127.0.0.1", web) and not port_open("127.0.0.1", grpc)


# 6. Pathological input: a message and exit 2, never a traceback.


@pytest.mark.parametrize(
    "value",
    ["-" * 1000 + "1", "-" * 5000 + "1", "0+" * 2000 + "0", "-" * 100000 + "1", "(-8)**(1/3)",
     "1e999", "10**10**10", "True"],
)  # fmt: skip
def test_6_pathological_expressions(value, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:  # argparse reports a bad value itself (exit 2)
        main(["analyze", "--state", f"{value},0,0,0,0"])
    assert e.value.code == 2
    path = _write(tmp_path / "s.toml", f'start = [0, 0, "{value}", 0, 0]\ngoal = [0, 0, 0, 0, 0]\n')
    assert main(["plan", str(path)]) == 2
    err = capsys.readouterr().err
    assert "error" in err and "Traceback" not in err


def test_6_deeply_nested_toml(tmp_path, capsys):
    path = _write(tmp_path / "deep.toml", "x = " + "[" * 5000 + "]" * 5000 + "\n")
    assert main(["plan", str(path)]) == 2
    assert "nested" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv", [["--time-scale", "1e9"], ["--fps", "1e6"], ["--timelapse", "1e9"]]
)
def test_6_absurd_play_options(argv, scenarios, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["play", str(scenarios["short"]), "--out", str(tmp_path / "x"), *argv])
    assert e.value.code == 2 and "supported range" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_6_absurd_time_scale_in_a_file(tmp_path, capsys):
    path = _write(tmp_path / "t.toml", SHORT.format(name="t", psi=0.2, x=0.1, y=0.1)
                  + "time_scale = 1e7\n")  # fmt: skip
    assert main(["play", str(path), "--out", str(tmp_path / "x"), *QUICK]) == 2
    assert "time_scale" in capsys.readouterr().err


# 7. "converged" is honest.


@pytest.mark.parametrize("psi", ["1e300", "1e17", "1e20"])
def test_7_huge_angles_are_rejected(psi, capsys):
    args = ["plan", "--start", f"0,0,{psi},0,0", "--goal", "0,0,0,0,0", "--k", "2.5", "--c", "0.02"]
    assert main(args) == 2
    assert "ψ" in capsys.readouterr().err


def test_7_converged_only_when_the_final_state_is_within_tol(monkeypatch):
    import sphere_rotors.planning.planner as planner
    from sphere_rotors.planning.params import RobotParams

    params = RobotParams(R=1.0, k=2.5, c=0.02)
    good = plan_motion((0, 0, 0.3, 0.2, 0.1), (0, 0, 0, 0, 0), params, PlannerOptions())
    assert good.converged and good.final_error <= good.options.tol
    real = planner.wrapped_difference
    monkeypatch.setattr(planner, "wrapped_difference", lambda a, b: real(a, b) + 0.5)
    bad = plan_motion((0, 0, 0.3, 0.2, 0.1), (0, 0, 0, 0, 0), params, PlannerOptions())
    assert not bad.converged and "misses the goal" in bad.message


# 8. A mistyped path never runs a shipped scenario.


@pytest.mark.parametrize("arg", ["/nonexistent/dir/paper_k2.5", "../../x/general.toml",
                                 "general.toml", "./paper_k2.5"])  # fmt: skip
def test_8_a_mistyped_path_is_an_error(arg, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["plan", arg]) == 2
    assert "no scenario file" in capsys.readouterr().err
    assert load_scenario("general").name == "general"  # a bare name still works


# 9. validate: bad input exits 2 before any work.


@pytest.mark.parametrize(
    "text",
    ["start = [0, 0,\n", 'start = [0,0,0,0,0]\ngoal = [0,0,0,0,0]\ncolour = "red"\n',
     "start = [0,0,0,0,0]\ngoal = [0,0,0,0,0]\n[robot]\nk = 0\n"],
)  # fmt: skip
def test_9_validate_bad_input_exits_2(text, tmp_path, scenarios, no_pipeline, capsys):
    bad = _write(tmp_path / "bad.toml", text)
    assert main(["validate", str(scenarios["short"]), str(bad), "--out", str(tmp_path / "v")]) == 2
    assert "bad.toml" in capsys.readouterr().err
    assert not (tmp_path / "v").exists()


# 10. Internal errors are messages that name the input.


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [("planner", "dT", "1e-300"), ("planner", "dT", "1e300"), ("robot", "R", "1e-9"),
     ("robot", "c", "1e9"), ("planner", "max_iterations", "1000000000")],
)  # fmt: skip
def test_10_out_of_range_settings_name_the_key(section, key, value, tmp_path, capsys):
    text = f"start = [0, 0, 0.2, 0, 0]\ngoal = [0, 0, 0, 0, 0]\n[{section}]\n{key} = {value}\n"
    with pytest.raises(ScenarioError, match=rf"\[{section}\] {key}: .* supported range"):
        load_scenario(_write(tmp_path / "r.toml", text))


# 11. Strict JSON everywhere.


def test_11_a_failed_playback_writes_strict_json(tmp_path, scenarios, capsys):
    out = tmp_path / "run"
    # The run fails (commands beyond the ctrlrange): exit 1, and its files are written.
    assert main(["play", str(scenarios["short"]), "--out", str(out), *QUICK,
                 "--time-scale", "0.01"]) == 1  # fmt: skip
    report = _strict_json(out / "report.json")
    assert report["passed"] is False and report["playback"]["status"] == "command_range"
    assert report["final_error"] == [None] * 5  # NaN is written as null
    for p in out.glob("*.json"):
        _strict_json(p)


# 12. Strict list parsing.


@pytest.mark.parametrize(
    ("value", "needle"),
    [("0,,0.2,0,0,0", "none empty"), ("0,0,0.2,0,0,", "none empty"), ("0,0,True,0,0", "True"),
     ("0,0,0.2,0", "5 comma-separated")],
)  # fmt: skip
def test_12_strict_state_lists(value, needle, capsys):
    with pytest.raises(SystemExit) as e:
        main(["plan", "--start", value, "--goal", "0,0,0,0,0"])
    assert e.value.code == 2 and needle in capsys.readouterr().err


def test_12_negative_values_reach_their_parser(capsys):
    code = main(["plan", "--start", "-0.5,0,0.2,0,0", "--goal", "0,0,0,0,0", "--k", "2.5",
                 "--c", "0.02", "--tol", "-1e-3"])  # fmt: skip
    assert code == 2 and "[planner] tol: -0.001 is outside" in capsys.readouterr().err
    # The steering plan: this goal is a reorientation in place, which the default optimiser
    # plans only in its relaxed rounds (15 s); the item is the parsing of negative values.
    assert main(["plan", "--start", "-0.5,0,0.2,0,0", "--goal", "0,0,0,0,0", "--k", "2.5",
                 "--c", "0.02", "--method", "steering", "--json"]) == 0  # fmt: skip


# 13. Bounded work.


def test_13_work_is_bounded_before_it_starts(capsys):
    t0 = time.perf_counter()
    code = main(["plan", "--start", "0,0,0.2,0,0", "--goal", "0,0,0,0,0", "--k", "2.5", "--c",
                 "0.02", "--eta", "1e-6", "--max-iterations", "1000000"])  # fmt: skip
    assert code == 2 and "max_iterations" in capsys.readouterr().err
    assert main(["plan", "paper_k2.5", "--max-iterations", "9" * 30]) == 2
    assert time.perf_counter() - t0 < 30  # nothing ran: both are refused at parse time


def test_scenario_names_are_checked_at_parse_time():
    base = {"start": [0, 0, 0.2, 0, 0], "goal": [0, 0, 0, 0, 0]}
    assert parse_scenario({**base, "name": "fine name 1"}).name == "fine name 1"
    for bad in ("../x", "", "a" * 101, "x\x00y"):
        with pytest.raises(ScenarioError, match="name"):
            parse_scenario({**base, "name": bad})
