"""Run folders from elsewhere are data: ``view`` and the other readers of saved runs open regular
files only, with a size cap, inside the folder; paths reach the Rerun viewer as paths, never as
options; strings from the files are printed with their control characters escaped (issue 36)."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sphere_rotors.app.untrusted import (
    JSON_MAX_BYTES,
    UntrustedFileError,
    printable,
    read_regular,
)
from sphere_rotors.app.view import recording_of, run_line
from sphere_rotors.app.viewer import LiveViewer, WebViewer, rerun_executable
from sphere_rotors.cli import main

from .support import subprocess_env

ANSI = "\x1b[31mred\x1b[0m\x1b]0;owned\x07\u202e"


def _run_folder(tmp_path: Path, name: str = "run") -> Path:
    folder = tmp_path / name
    folder.mkdir()
    (folder / "recording.rrd").write_bytes(b"not read before the report is checked")
    return folder


def _view(*args: str, cwd: Path, timeout: float = 60) -> subprocess.CompletedProcess:
    """``sphere-rotors view ...`` in a subprocess with a deadline (a hang fails the test)."""
    return subprocess.run([sys.executable, "-m", "sphere_rotors", "view", *args], cwd=cwd,
                          env=subprocess_env(), capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip


def test_view_refuses_a_report_linked_to_dev_zero(tmp_path, capsys):
    run = _run_folder(tmp_path)
    (run / "report.json").symlink_to("/dev/zero")
    assert main(["view", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "report.json" in err and "Traceback" not in err


def test_view_refuses_a_recording_that_is_a_device(tmp_path, capsys):
    (tmp_path / "zero.rrd").symlink_to("/dev/zero")
    assert main(["view", str(tmp_path / "zero.rrd")]) == 2
    assert "zero.rrd: a device, not a regular file" in capsys.readouterr().err


def test_view_refuses_a_4_gib_sparse_report(tmp_path, capsys):
    run = _run_folder(tmp_path)
    with open(run / "report.json", "wb") as fh:
        fh.truncate(4 * 2**30)  # sparse: no disk used
    assert main(["view", str(run)]) == 2
    err = capsys.readouterr().err
    assert "report.json: 4.0 GiB, larger than the 16 MiB" in err


def _within(seconds: float, fifo: Path, call):
    """``call()`` in a thread; a call still blocked after ``seconds`` (on a FIFO's open) is
    released by opening the FIFO's other end, and fails the test."""
    box: dict = {}

    def run():
        try:
            box["value"] = call()
        except Exception as e:  # handed to the test
            box["error"] = e

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(seconds)
    if t.is_alive():
        fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)  # the reader waits: this succeeds
        os.close(fd)
        t.join(5)
        pytest.fail(f"blocked on the FIFO {fifo} for {seconds} s")
    return box


def test_view_refuses_fifos_without_hanging(tmp_path):
    """A FIFO report or recording is refused at once (on c85190e ``view`` blocked on the
    report's open forever)."""
    run = _run_folder(tmp_path)
    os.mkfifo(run / "report.json")
    box = _within(10, run / "report.json", lambda: main(["view", str(run)]))
    assert box.get("value") == 2, box
    (run / "report.json").unlink()
    (run / "recording.rrd").unlink()
    os.mkfifo(run / "recording.rrd")
    box = _within(10, run / "recording.rrd", lambda: recording_of(run))
    assert isinstance(box.get("error"), UntrustedFileError), box
    assert "recording.rrd: a FIFO, not a regular file" in str(box["error"])


@pytest.mark.slow
def test_view_of_a_fifo_report_exits_2_in_a_subprocess(tmp_path):
    run = _run_folder(tmp_path)
    os.mkfifo(run / "report.json")
    res = _view(str(run), cwd=tmp_path)  # its deadline catches a hang
    assert res.returncode == 2, res.stderr
    assert "report.json: a FIFO, not a regular file" in res.stderr


def test_view_is_not_led_out_of_the_folder_by_links(tmp_path, capsys):
    run = _run_folder(tmp_path)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "report.json").write_text('{"scenario": "x", "status": "passed"}', "utf-8")
    (run / "report.json").symlink_to(outside / "report.json")
    assert main(["view", str(run)]) == 2
    assert "report.json: a link that leads out of" in capsys.readouterr().err
    (run / "report.json").unlink()
    (run / "recording.rrd").unlink()
    (outside / "recording.rrd").write_bytes(b"x")
    (run / "recording.rrd").symlink_to(outside / "recording.rrd")
    assert main(["view", str(run)]) == 2
    assert "recording.rrd: a link that leads out of" in capsys.readouterr().err
    # A link inside the folder is followed.
    (run / "recording.rrd").unlink()
    (run / "data.rrd").write_bytes(b"x")
    (run / "recording.rrd").symlink_to("data.rrd")
    (run / "report.json").symlink_to("data.json")
    (run / "data.json").write_text('{"scenario": "linked", "status": "passed"}', "utf-8")
    assert run_line(run) == "run       linked: passed"


def test_report_strings_are_printed_with_control_characters_escaped(tmp_path):
    run = _run_folder(tmp_path)
    report = {"scenario": f"s{ANSI}", "status": f"passed{ANSI}", "cause": f"c{ANSI}\nnext"}
    (run / "report.json").write_text(json.dumps(report), encoding="utf-8")
    line = run_line(run)
    assert line is not None
    assert line.isprintable(), repr(line)  # no ESC, BEL, newline or bidi override left
    assert line.count("\\x1b[31mred\\x1b[0m\\x1b]0;owned\\x07\\u202e") == 3
    assert line.endswith("\\nnext")
    assert printable("plain ünïcode π") == "plain ünïcode π"


def test_report_bombs_are_unreadable_not_a_traceback(tmp_path):
    """Nesting deep enough to exhaust the JSON parser's recursion, and non-JSON: a line saying
    the report is unreadable (the recording can still be viewed)."""
    run = _run_folder(tmp_path)
    (run / "report.json").write_text("[" * 200_000 + "]" * 200_000, encoding="utf-8")
    assert run_line(run) == f"run       {run / 'report.json'}: unreadable (not JSON)"
    (run / "report.json").write_bytes(b"\xff\xfe")
    assert "unreadable" in (run_line(run) or "")


def test_read_regular_caps_the_size_on_the_open_file(tmp_path):
    p = tmp_path / "f.json"
    p.write_bytes(b"x" * (JSON_MAX_BYTES + 1))
    with pytest.raises(UntrustedFileError, match="larger than the 16 MiB"):
        read_regular(p, limit=JSON_MAX_BYTES)
    p.write_bytes(b"{}")
    assert read_regular(p, limit=JSON_MAX_BYTES, inside=tmp_path) == b"{}"


def test_viewer_commands_pass_paths_that_cannot_be_options(tmp_path, monkeypatch):
    """A run folder named ``--save=zz``: the recording reaches ``rerun`` absolute and after
    ``--`` (on c85190e it was the bare ``--save=zz/recording.rrd``, an option that writes)."""
    monkeypatch.chdir(tmp_path)
    rrd = Path("--save=zz") / "recording.rrd"
    exe = ["rerun"]
    monkeypatch.setattr("sphere_rotors.app.viewer.rerun_executable", lambda: exe)
    for cmd in (WebViewer(rrd).cmd, LiveViewer(paths=[rrd]).cmd):
        assert cmd[-2:] == ["--", str(tmp_path / rrd)], cmd
        assert not any(a.startswith("--save") for a in cmd), cmd


def _tiny_recording(path: Path) -> None:
    import rerun as rr

    rec = rr.RecordingStream("hostile_test")
    rec.save(str(path))
    rec.log("points", rr.Points3D([[0.0, 0.0, 0.0]]))
    rec.flush()
    del rec


@pytest.mark.slow
def test_view_of_a_folder_named_like_an_option_serves_it_and_writes_nothing(tmp_path):
    if rerun_executable() is None:
        pytest.skip("the Rerun viewer binary (rerun) is not installed")
    run = tmp_path / "--save=zz"
    run.mkdir()
    _tiny_recording(run / "recording.rrd")
    (run / "report.json").write_text(json.dumps({"scenario": "opt", "status": "passed"}), "utf-8")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    t0 = time.monotonic()
    res = _view("--serve-seconds", "2", "--", "--save=zz", cwd=tmp_path, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "run       opt: passed" in res.stdout
    assert "serving   http://127.0.0.1:" in res.stdout and "web viewer stopped" in res.stdout
    assert "may take up to a minute to load" in res.stdout
    assert f"sphere-rotors view {shlex.quote(str(run))} --native" in res.stdout
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
    assert time.monotonic() - t0 < 100


def test_serving_notes_the_slow_software_web_viewer_and_the_native_command():
    from sphere_rotors.app.view import slow_web_viewer_note

    note = slow_web_viewer_note(Path("-x/recording.rrd"))
    assert "may take up to a minute to load" in note and "software" in note
    assert note.endswith("sphere-rotors view ./-x --native")
    assert slow_web_viewer_note(Path("/a b/c.rrd")).endswith("view '/a b/c.rrd' --native")


@pytest.mark.slow
def test_error_messages_escape_names_from_a_folder(tmp_path, capsys):
    """A foreign file named with a terminal escape in an output folder: the refusal names it
    escaped (every ``error:`` line goes through :func:`printable`)."""
    out = tmp_path / "out"
    out.mkdir()
    (out / f"x{ANSI}").write_text("", encoding="utf-8")
    assert main(["play", "paper_k2.5", "--out", str(out), "--no-video", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "holds files sphere-rotors did not write" in err and "\\x1b[31mred" in err, err
    assert "\x1b" not in err and "\x07" not in err and "\u202e" not in err


def test_a_huge_scenario_file_is_refused_unread(tmp_path, capsys):
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:
        fh.truncate(3 * 2**30)  # sparse; on c85190e read whole into memory
    assert main(["plan", str(big)]) == 2
    assert "big.toml: 3.0 GiB, larger than the 1 MiB" in capsys.readouterr().err


def test_dangling_and_looping_links_and_long_fields(tmp_path, capsys):
    run = _run_folder(tmp_path)
    (run / "recording.rrd").unlink()
    (run / "recording.rrd").symlink_to("missing.rrd")
    assert main(["view", str(run)]) == 2
    assert "recording.rrd: No such file or directory" in capsys.readouterr().err
    (run / "recording.rrd").unlink()
    (run / "recording.rrd").symlink_to("recording.rrd")  # a loop
    assert main(["view", str(run)]) == 2
    assert "recording.rrd: Too many levels of symbolic links" in capsys.readouterr().err
    (run / "recording.rrd").unlink()
    (run / "recording.rrd").write_bytes(b"x")
    (run / "report.json").write_text(json.dumps({"scenario": "s" * 10**6, "status": "x"}),
                                     encoding="utf-8")  # fmt: skip
    line = run_line(run)
    assert line is not None and len(line) < 400 and "s…: x" in line
