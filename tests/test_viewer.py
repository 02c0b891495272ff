"""Viewer links and processes: ``play --serve`` prints the link that opens the served recording,
``play --spawn`` starts the viewer before the run and reports one that cannot start."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from sphere_rotors.app.viewer import (
    LiveViewer,
    ViewerError,
    free_port,
    port_open,
    rerun_executable,
    viewer_url,
)

from .support import subprocess_env

SHORT = """\
name = "short"
start = [0, 0, 0.4, 0.3, 0.2]
goal = [0, 0, 0, 0, 0]

[planner]
tol = 1e-2

[simulation]
tolerance = 1e-2
fidelity_tolerance = 1e-2
"""
SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "run_scenario.py"
LINK = re.compile(r"http://127\.0\.0\.1:(\d+)/\?url=(\S+)")


def _needs_rerun() -> None:
    if rerun_executable() is None:
        pytest.skip("the Rerun viewer binary (rerun) is not installed")


@pytest.fixture(scope="module")
def short(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("scenario") / "short.toml"
    p.write_text(SHORT, encoding="utf-8")
    return p


def test_viewer_url_points_the_web_viewer_at_the_grpc_proxy():
    url = viewer_url(9090, 9876)
    query = urllib.parse.parse_qs(urllib.parse.urlparse(url).query)
    assert url.startswith("http://127.0.0.1:9090/?url=")
    assert query["url"] == ["rerun+http://127.0.0.1:9876/proxy"]


def _stop_serving(proc: subprocess.Popen) -> None:
    """Stop a serving command like Ctrl-C (SIGTERM): it exits 0 saying the viewer stopped."""
    proc.send_signal(signal.SIGTERM)
    rest, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0 and "web viewer stopped" in rest, (proc.returncode, rest[-2000:])


@pytest.mark.slow
def test_serve_prints_a_link_with_the_recording_and_serves_it(tmp_path, short):
    _needs_rerun()
    grpc = free_port()
    cmd = [sys.executable, str(SCRIPT), str(short), "--out", str(tmp_path / "served"),
           "--no-video", "--no-progress", "--serve", "--serve-seconds", "20",
           "--grpc-port", str(grpc)]  # fmt: skip
    env = subprocess_env()
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        assert proc.stdout is not None
        match = None
        for line in proc.stdout:
            match = LINK.search(line)
            if match:
                break
        assert match, "no link printed"
        web = int(match.group(1))
        source = urllib.parse.unquote(match.group(2))
        assert source == f"rerun+http://127.0.0.1:{grpc}/proxy"
        assert port_open("127.0.0.1", grpc)
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=60) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        _stop_serving(proc)  # serving works: stop it instead of waiting the 20 s out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.slow
@pytest.mark.skipif(
    bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")),
    reason="a display is available: the native viewer would open",
)
def test_spawn_reports_a_viewer_that_cannot_start_before_the_run(tmp_path, short):
    _needs_rerun()
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = os.environ.get("MUJOCO_GL", "egl")
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, str(SCRIPT), str(short), "--out", str(tmp_path / "x"),
                          "--no-video", "--no-progress", "--spawn"],
                         env=env, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr.startswith("error: the Rerun viewer exited at once")
    assert "DISPLAY" in res.stderr  # the viewer's own reason is passed on
    assert not (tmp_path / "x").exists(), "the run went ahead without its viewer"
    assert "wrote" not in res.stdout
    assert time.monotonic() - t0 < 60


def test_live_viewer_error_names_the_cause(monkeypatch):
    _needs_rerun()
    viewer = LiveViewer()
    viewer.cmd = [
        sys.executable,
        "-c",
        "import sys; print('Error: no screen', file=sys.stderr); sys.exit(3)",
    ]
    with pytest.raises(ViewerError, match=r"code 3\): Error: no screen"):
        viewer.start()
    assert viewer.proc is None


def _digests(folder: Path) -> dict[str, tuple[int, str]]:
    """Every file of ``folder`` (hidden ones included): modification time and SHA-256."""
    import hashlib

    return {p.name: (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
            for p in sorted(folder.iterdir())}  # fmt: skip


def _download(exe: list[str], source: str, folder: Path, deadline_s: float = 120.0) -> Path:
    """What the gRPC proxy at ``source`` serves, saved by ``rerun download``. The download
    follows the live stream and does not end by itself: it is stopped once its file has not
    grown for 3 s."""
    proc = subprocess.Popen([*exe, "download", source, "-o", str(folder)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        size, since, end = -1, time.monotonic(), time.monotonic() + deadline_s
        while time.monotonic() < end and proc.poll() is None:
            files = list(folder.glob("*.rrd"))
            now = files[0].stat().st_size if files else -1
            if now != size:
                size, since = now, time.monotonic()
            elif size > 0 and time.monotonic() - since > 3.0:
                break
            time.sleep(0.25)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    (path,) = folder.glob("*.rrd")
    return path


@pytest.mark.slow
def test_view_serves_an_existing_run_without_touching_it(tmp_path, short):
    """``view RUN`` runs nothing: the folder is left as it was (trace.npz included), the printed
    link returns the viewer's page, and the recording its gRPC proxy serves is the folder's
    (downloaded with ``rerun download`` and compared with ``rerun rrd compare``)."""
    _needs_rerun()
    exe = rerun_executable()
    assert exe is not None
    run = tmp_path / "run"
    res = subprocess.run([sys.executable, str(SCRIPT), str(short), "--out", str(run),
                          "--no-video", "--no-progress"], env=subprocess_env(),
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert (run / "recording.rrd").is_file(), res.stdout + res.stderr
    before = _digests(run)
    grpc = free_port()
    cmd = [sys.executable, "-m", "sphere_rotors", "view", str(run), "--serve",
           "--serve-seconds", "120", "--grpc-port", str(grpc)]  # fmt: skip
    proc = subprocess.Popen(cmd, env=subprocess_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip
    try:
        assert proc.stdout is not None
        head, match = [], None
        for line in proc.stdout:
            head.append(line)
            match = LINK.search(line)
            if match:
                break
        assert match, "no link printed: " + "".join(head)
        assert any(line.startswith("run       short: ") for line in head), head
        with urllib.request.urlopen(match.group(0), timeout=60) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        source = urllib.parse.unquote(match.group(2))
        assert source == f"rerun+http://127.0.0.1:{grpc}/proxy"
        served = _download(exe, source, tmp_path / "downloaded")
        same = subprocess.run([*exe, "rrd", "compare", str(run / "recording.rrd"), str(served)],
                              capture_output=True, text=True, timeout=120)  # fmt: skip
        assert same.returncode == 0, same.stdout[-1000:] + same.stderr[-1000:]
        _stop_serving(proc)  # not after the 120 s
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert _digests(run) == before
    assert not (tmp_path / ".previous").exists() and not (run / ".previous").exists()


def test_view_of_a_folder_without_a_recording_exits_2(tmp_path, capsys):
    from sphere_rotors.cli import main

    (tmp_path / "report.json").write_text("{}", encoding="utf-8")
    assert main(["view", str(tmp_path)]) == 2
    assert "holds no recording.rrd" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "report.json")]) == 2
    assert "neither a run folder nor an .rrd" in capsys.readouterr().err
