"""Every write failure names its file: a full disk (ENOSPC) or a file over the size limit (EFBIG)
found by a ``write`` (whose OSError names no file) is ``error: FILE: reason``, exit 1, and leaves
nothing half-written (issue 36)."""

from __future__ import annotations

import errno
import os
import pathlib
import re
import resource
import signal
import subprocess
import sys

import pytest

from sphere_rotors.app.atomic import write_atomic
from sphere_rotors.app.outputs import OutputFolder
from sphere_rotors.cli import main

from .support import subprocess_env
from .test_viewer import SHORT

QUICK = ["--no-video", "--no-progress"]


def _disk_fills(monkeypatch):
    """``Path.write_bytes`` writes half, then fails as a full disk does: ENOSPC from ``write``,
    an OSError without a file name."""
    real = pathlib.Path.write_bytes

    def full(self, data):
        real(self, data[: len(data) // 2])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(pathlib.Path, "write_bytes", full)


def test_a_full_disk_in_the_atomic_writer_names_the_file(tmp_path, monkeypatch):
    target = tmp_path / "state.json"
    _disk_fills(monkeypatch)
    with pytest.raises(OSError) as e:
        write_atomic(target, "x" * 1000)
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(target)
    assert list(tmp_path.iterdir()) == []  # no temporary file left, nothing half-written


def test_a_full_disk_in_an_output_folder_names_the_file(tmp_path, monkeypatch):
    _disk_fills(monkeypatch)
    out = tmp_path / "out"
    with pytest.raises(OSError) as e, OutputFolder(out) as folder:
        folder.write("plan.json", "{}" * 100)
    assert e.value.filename == str(out / "plan.json")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_play_on_a_full_disk_prints_error_file_reason(tmp_path, monkeypatch, capsys):
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT, encoding="utf-8")
    out = tmp_path / "out"
    _disk_fills(monkeypatch)
    assert main(["play", str(scenario), "--out", str(out), *QUICK]) == 1
    err = capsys.readouterr().err
    assert f"error: {out / 'plan.json'}: No space left on device" in err, err
    assert "Traceback" not in err and not out.exists()


def _limit_file_size() -> None:  # in the child, before exec
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # write() fails with EFBIG instead
    resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))


@pytest.mark.slow
def test_play_over_the_file_size_limit_prints_error_file_reason(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT, encoding="utf-8")
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "sphere_rotors", "play", str(scenario), "--out",
                          str(out), *QUICK], env={**subprocess_env(), "PYTHONDONTWRITEBYTECODE": "1"},
                         preexec_fn=_limit_file_size, capture_output=True, text=True,
                         timeout=600)  # fmt: skip
    assert res.returncode == 1, res.stdout[-2000:] + res.stderr[-2000:]
    m = re.search(r"^error: (\S+): File too large$", res.stderr, re.M)
    assert m, res.stderr[-2000:]
    assert pathlib.Path(m.group(1)).parent == out, m.group(1)
    assert "Traceback" not in res.stderr and not out.exists()


@pytest.mark.slow
def test_a_recording_over_the_file_size_limit_fails_the_run(tmp_path):
    """Rerun's own file sink logged EFBIG and went on (c85190e: exit 0, a truncated
    recording.rrd in the run); the recording is written by the project, the error named."""
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT, encoding="utf-8")
    cmd = [sys.executable, "-m", "sphere_rotors", "play", str(scenario), *QUICK, "--out"]
    env = {**subprocess_env(), "PYTHONDONTWRITEBYTECODE": "1"}
    first = subprocess.run([*cmd, str(tmp_path / "free")], env=env, capture_output=True,
                           text=True, timeout=600)  # fmt: skip
    assert first.returncode == 0, first.stderr[-2000:]
    sizes = {p.name: p.stat().st_size for p in (tmp_path / "free").iterdir()}
    others = max(v for k, v in sizes.items() if k != "recording.rrd")
    assert sizes["recording.rrd"] > others, sizes  # the limit below stops the recording only
    limit = (sizes["recording.rrd"] + others) // 2

    def limited() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    out = tmp_path / "out"
    res = subprocess.run([*cmd, str(out)], env=env, preexec_fn=limited, capture_output=True,
                         text=True, timeout=600)  # fmt: skip
    assert res.returncode == 1, res.stdout[-2000:] + res.stderr[-2000:]
    assert f"error: {out / 'recording.rrd'}: File too large" in res.stderr, res.stderr[-2000:]
    assert not out.exists()
