"""``sphere-rotors demo`` (``make demo``), the run folders' ``paths.png``, and the labels of issue
37: the planner of a plan, a minimum-time plan's own parts, one motion time, angles in the goal's
branch, the nearest key of an unknown one, progress lines off a terminal."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

from sphere_rotors.app.views import PART_COLOURS, PART_LABELS
from sphere_rotors.cli import main
from sphere_rotors.io.scenario_files import ScenarioError, parse_scenario

from .support import scenario_file

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: A short motion (the minimum-time default; a few seconds of simulation).
SHORT = """\
name = "short"
start = [0, 0, 0.4, 0.3, 0.2]
goal = [0, 0, 0, 0, 0]
"""


def png_pixels(path: Path) -> np.ndarray:
    """The RGB pixels of a PNG file, after checking that it is one (signature, a decodable
    image of a sensible size)."""
    from PIL import Image

    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.format == "PNG" and im.width >= 400 and im.height >= 300
        return np.asarray(im.convert("RGB"))


def has_colour(pixels: np.ndarray, rgb: tuple[float, ...], tol: int = 12, least: int = 30) -> bool:
    """At least ``least`` pixels within ``tol`` of ``rgb`` (0-255 or 0-1 components)."""
    target = np.array([c * 255 if max(rgb) <= 1 else c for c in rgb])
    return int((np.abs(pixels.astype(int) - target).max(axis=-1) <= tol).sum()) >= least


# ----------------------------------------------------------------------------------------------
# The demo


@pytest.mark.slow
def test_the_demo_writes_both_runs_their_summary_and_the_comparison(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--no-video", "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    runs = {r["folder"]: r for r in summary["runs"]}
    assert set(runs) == {"steering", "minimum_time"} and summary["passed"]
    for name, r in runs.items():
        folder = out / name
        report = json.loads((folder / "report.json").read_text())
        plan = json.loads((folder / "plan.json").read_text())
        # A complete run folder, as play writes it, with the figures.
        assert {"plan.json", "plan.csv", "commands.csv", "trace.npz", "report.json", "report.md",
                "recording.rrd", "run.json", "binding.png", "paths.png"} <= {
                    p.name for p in folder.iterdir()}  # fmt: skip
        assert r["planner"] == name == plan["planner"] == report["plan"]["planner"]
        assert r["verdict"] == report["status"] == "passed"
        assert r["planned_seconds"] == pytest.approx(plan["duration"], rel=1e-12)
        # Executed: the time plan's motion, not the simulated seconds with the tail.
        assert r["executed_seconds"] == report["time_plan"]["executed_duration"]
        assert r["executed_seconds"] < report["executed_duration"]
        # The rolling distance of the plan, and the one MuJoCo rolled, agree.
        assert r["rolling_distance"] == pytest.approx(plan["quality"]["rolling_distance"])
        assert r["rolling_distance_mujoco"] == pytest.approx(r["rolling_distance"], rel=1e-3)
        png_pixels(folder / "paths.png")
    assert runs["steering"]["scenario"] == "paper_k2.5"
    assert plan_of(out / "steering")["options"]["eta"] == 0.6  # the paper's own options
    s, m = runs["steering"], runs["minimum_time"]
    assert m["executed_seconds"] < 0.2 * s["executed_seconds"]
    assert m["rolling_distance"] < 0.2 * s["rolling_distance"]
    # Same start, goal and robot.
    ps, pm = plan_of(out / "steering"), plan_of(out / "minimum_time")
    assert ps["start"] == pm["start"] and ps["goal"] == pm["goal"] and ps["params"] == pm["params"]
    md = (out / "summary.md").read_text()
    for r in runs.values():
        assert f"| {r['folder']}/ |" in md and f"{r['executed_seconds']:.3f}" in md
    png_pixels(out / "comparison.png")
    assert "summary.md" in capsys.readouterr().out


def plan_of(folder: Path) -> dict:
    return json.loads((folder / "plan.json").read_text())


def test_the_demo_refuses_a_foreign_folder_before_any_work(tmp_path, capsys):
    (tmp_path / "mine.txt").write_text("not sphere-rotors'")
    assert main(["demo", "--out", str(tmp_path), "--no-video", "--no-progress"]) == 2
    assert "did not write" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.txt"]


# ----------------------------------------------------------------------------------------------
# paths.png of a played run


@pytest.fixture(scope="module")
def played(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("played") / "run"
    short = scenario_file(tmp_path_factory, SHORT)
    assert main(["play", str(short), "--out", str(out), "--no-video", "--no-progress"]) == 0
    return out


def test_a_played_run_has_a_paths_png_coloured_by_its_parts(played):
    """paths.png is a valid PNG drawn in the colours of the plan's parts (the minimum-time
    motion's launch) and listed in the folder's manifest."""
    assert json.loads((played / "plan.json").read_text())["planner"] == "minimum_time"
    pixels = png_pixels(played / "paths.png")
    assert has_colour(pixels, PART_COLOURS["optimal"])
    assert "paths.png" in json.loads((played / ".sphere_rotors.json").read_text())["files"]


def test_the_paths_figure_of_a_steering_plan_shows_its_parts(tmp_path):
    from sphere_rotors.app.paths_figure import write_paths_png
    from sphere_rotors.planning.params import RobotParams
    from sphere_rotors.planning.planner import PlannerOptions, plan_motion

    res = plan_motion((0, 0, 0.8, 1.0, 0.5), (0, 0, 0, 0, 0), RobotParams(R=1.0, k=2.5, c=0.02),
                      PlannerOptions(method="steering", timing="quintic"))  # fmt: skip
    kinds = {p.kind for seg in res.plan.segments for p in seg.pieces}
    assert {"heading", "position_a", "position_b"} <= kinds
    pixels = png_pixels(write_paths_png(res.plan, tmp_path / "paths.png", "steering"))
    for kind in ("heading", "position_a", "position_b"):
        assert has_colour(pixels, PART_COLOURS[kind]), kind


# ----------------------------------------------------------------------------------------------
# Labels


def test_plan_of_a_minimum_time_motion_names_its_own_parts_in_the_goals_branch(capsys):
    """The minimum-time motion's parts are its launch and landing (not "steering" parts of a
    plan it started from), and the heading that reaches ψ = 1.5 − 2π is printed as the goal's
    1.5, saying so."""
    args = ["plan", "--start", "0,0,-2,0,0", "--goal", "0,0,1.5,1,0", "--k", "2.5", "--c", "0.02"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "steering" not in text and "started from" not in text
    assert "by the minimum-time planner" in text
    assert re.search(r"^  launch +\d", text, re.M) and re.search(r"^  landing +\d", text, re.M)
    final = re.search(r"^final +\((.*)\)$", text, re.M)
    assert final is not None
    psi = float(final.group(1).split(",")[2])
    assert psi == pytest.approx(1.5, abs=1e-9)
    assert "goal's branch" in text and "-4.783185 = +1.500000 − 2π" in text
    # --json keeps the plan's own value, and says which planner made it.
    assert main([*args, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["planner"] == "minimum_time" and out["final_state"][2] == pytest.approx(
        1.5 - 2 * np.pi, abs=1e-9
    )
    assert [p["name"] for p in out["parts"]] == ["launch", "landing"]


def test_plan_of_the_paper_example_says_it_is_the_papers_steering_planner(capsys):
    assert main(["plan", "paper_k2.5"]) == 0
    text = capsys.readouterr().out
    assert "by the paper's steering planner (Fig. 3)" in text
    assert "goal's branch" not in text  # ψ = 3π/4 → 0 needs no shift


def test_one_motion_time_for_play_validate_and_the_report(tmp_path_factory):
    """play's log, validate's table and report.md print the same motion time, from one quantity
    (the time plan's executed motion, without the zero-command tail) and one format."""
    from sphere_rotors.app.report import report_markdown
    from sphere_rotors.batch.validation import TABLE_HEADER, _cells, result_row
    from sphere_rotors.io.scenario_files import load_scenario
    from sphere_rotors.planning.timing.time_plan import motion_seconds
    from sphere_rotors.simulation.pipeline import run_pipeline

    lines: list[str] = []
    run = run_pipeline(load_scenario(scenario_file(tmp_path_factory, SHORT)), log=lines.append)
    tp = run.playback.time_plan
    assert tp is not None and run.motion_duration == tp.executed_duration
    assert run.motion_duration < run.playback.executed_duration  # the tail is not motion
    text = motion_seconds(run.motion_duration)
    assert re.fullmatch(r"\d+\.\d{3}", text)
    playback = next(line for line in lines if line.startswith("playback"))
    assert f"{text} s of motion" in playback
    row = result_row(run)
    cells = dict(zip(TABLE_HEADER, _cells(row), strict=True))
    assert cells["motion [s]"] == text
    assert cells["planner"] == row["planner"] == "minimum_time"
    assert cells["timing"] == "time-optimal"
    assert f"({text} s of motion)" in report_markdown(run.to_dict(), "short")


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"planner": {"tolerance": 1e-3}}, "tolerance (did you mean 'tol'?)"),
        ({"planner": {"etta": 0.5}}, "etta (did you mean 'eta'?)"),
        ({"simulation": {"tolerence": 1e-3}}, "tolerence (did you mean 'tolerance'?)"),
        ({"goall": [0, 0, 0, 0, 0]}, "goall (did you mean 'goal'?)"),
        ({"colour": 1}, "unknown key(s) colour; allowed"),  # nothing near: no guess
    ],
)
def test_an_unknown_scenario_key_suggests_the_nearest_allowed_one(data, needle):
    base = {"start": [0, 0, 0, 1, 0], "goal": [0, 0, 0, 0, 0]}
    with pytest.raises(ScenarioError) as info:
        parse_scenario({**base, **data})
    assert needle in str(info.value)


def test_an_unknown_campaign_key_suggests_the_nearest_allowed_one():
    from sphere_rotors.batch.spec import CampaignError, parse_spec

    base = {"name": "x", "seed": 1, "cases": 2, "goal": {"x": 1.0}}
    for data, needle in (({"seeds": 1}, "seeds (did you mean 'seed'?)"),
                         ({"planner": {"tolerance": 1e-3}}, "tolerance (did you mean 'tol'?)"),
                         ({"goal": {"x": {"unifrom": [0, 1]}}}, "(did you mean 'uniform'?)")):  # fmt: skip
        with pytest.raises(CampaignError) as info:
            parse_spec({**base, **data})
        assert needle in str(info.value), str(info.value)


def test_progress_off_a_terminal_is_plain_periodic_lines():
    """Not a terminal: whole lines (no carriage return), one per tenth at most every 2 s, one at
    least every 30 s, and one at the end; a terminal gets tqdm's bar."""
    from sphere_rotors.io.progress import PlainProgress, progress_bar

    now = [0.0]
    log = io.StringIO()
    bar = PlainProgress(total=100, desc="rendering", unit="frame", file=log, clock=lambda: now[0])
    for _ in range(100):
        now[0] += 0.5  # 50 s in all
        bar.update(1)
    bar.close()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert 8 <= len(lines) <= 11, lines
    assert lines[-1] == "rendering: 100/100 frame (100 %), done in 50.0 s"
    # A slow job: a line at least every 30 s though no tenth is done.
    log = io.StringIO()
    bar = PlainProgress(total=1000, desc="cases", file=log, clock=lambda: now[0])
    for _ in range(4):
        now[0] += 31.0
        bar.update(1)
    assert len(log.getvalue().splitlines()) == 4
    assert isinstance(progress_bar(total=3, file=io.StringIO()), PlainProgress)


def test_the_batch_progress_bar_writes_plain_lines_into_a_log(monkeypatch):
    from sphere_rotors.batch import engine

    log = io.StringIO()
    monkeypatch.setattr("sys.stderr", log)
    bar = engine.ProgressBar(3, desc="validate", unit="scenario")
    for status in ("passed", "failed", "passed"):
        bar.update(status)
    bar.close()
    text = log.getvalue()
    assert "\r" not in text and "\x1b" not in text
    assert text.splitlines()[-1].startswith("validate: 3/3 scenario (100 %), passed 2, failed 1")


def test_the_video_of_a_minimum_time_motion_names_and_shows_its_parts():
    """The overlay names the minimum-time motion's launch and landing, and the legend lists its
    path colour (it listed only the steering parts' colours)."""
    from sphere_rotors.app.overlay import legend_entries, overlay_lines
    from sphere_rotors.planning.methods import plan_by_method
    from sphere_rotors.planning.planner_options import PlannerOptions
    from sphere_rotors.planning.timing.options import TimingOptions
    from sphere_rotors.simulation.robot import build_robot

    from .support import trace_from_plan

    robot = build_robot(k=2.5)
    res = plan_by_method((0, 0, 0.4, 0.3, 0.2), (0, 0, 0, 0, 0), robot.planner_params,
                         PlannerOptions(), robot.time_limits(TimingOptions()))  # fmt: skip
    assert res.planner == "minimum_time"
    trace = trace_from_plan(res.plan, dt=0.01)
    names = {overlay_lines(trace, i)[1] for i in range(len(trace))}
    assert names == {"minimum-time motion: launch", "minimum-time motion: landing"}
    entries = dict(legend_entries(trace))
    assert entries[PART_LABELS["optimal"]] == PART_COLOURS["optimal"]


def test_the_campaign_report_names_the_planner_of_older_rows_too():
    """Rows written before the planner column (no column, or nulls after a resume) get it from
    plan_method; a case that made no plan gets ``-``."""
    import pyarrow as pa

    from sphere_rotors.batch.report import _planners

    methods = ["optimal", "steering", None]
    old = pa.table({"plan_method": methods})
    assert _planners(old) == ["minimum_time", "steering", "-"]
    resumed = pa.table({"plan_method": methods, "planner": [None, "steering", None]})
    assert _planners(resumed) == ["minimum_time", "steering", "-"]


def test_an_output_folder_holds_run_folders_committed_with_it(tmp_path):
    """The demo's folder: two run folders, each written all or nothing, inside one folder
    written all or nothing; a second demo replaces the first whole (kept in .previous/), and a
    demo that fails leaves the first one as it was."""
    from sphere_rotors.io.outputs import OutputFolder

    out = tmp_path / "demo"

    def demo(text: str, fail: bool = False) -> None:
        with OutputFolder(out) as folder:
            for name in ("steering", "minimum_time"):
                with OutputFolder(folder.folder(name)) as run:
                    run.write("report.md", f"{name} {text}")
                    run.commit()
            if fail:
                raise RuntimeError("interrupted")
            folder.write("summary.md", text)
            folder.commit()

    demo("first")
    demo("second")
    assert (out / "summary.md").read_text() == "second"
    assert (out / "steering" / "report.md").read_text() == "steering second"
    assert (out / ".previous" / "minimum_time" / "report.md").read_text() == "minimum_time first"
    manifest = json.loads((out / ".sphere_rotors.json").read_text())["files"]
    assert manifest == ["minimum_time", "steering", "summary.md"]
    with pytest.raises(RuntimeError):
        demo("third", fail=True)
    assert (out / "steering" / "report.md").read_text() == "steering second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]  # no staging left
