"""examples/quickstart.ipynb runs from top to bottom (plan, play, check, video, recording)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parent.parent / "examples" / "quickstart.ipynb"
#: Seconds per cell (the playback cell is the longest, a few seconds on two cores).
CELL_TIMEOUT = 300


@pytest.mark.slow
def test_quickstart_notebook_executes(tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    from jupyter_client.kernelspec import NoSuchKernel

    monkeypatch.setenv("SPHERE_ROTORS_EXAMPLE_OUT", str(tmp_path / "out"))
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})  # fmt: skip
    try:
        client.execute()
    except NoSuchKernel:
        pytest.skip("no python3 Jupyter kernel is installed")
    outputs = "".join(
        o.get("text", "") + str(o.get("data", {}).get("text/plain", ""))
        for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
    )  # fmt: skip
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]  # fmt: skip
    assert not errors, errors
    leftover = []
    for d in Path("/proc").iterdir() if Path("/proc/self").exists() else ():
        if d.name.isdigit():
            try:
                cmdline = (d / "cmdline").read_bytes().decode(errors="replace")
            except OSError:
                continue
            if "--serve-web" in cmdline and str(tmp_path) in cmdline:
                leftover.append(d.name)
    assert not leftover, f"the notebook's web viewer outlived it: {leftover}"
    assert "converged" in outputs and "passed: True" in outputs
    assert "?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A" in outputs
    assert (tmp_path / "out" / "video.mp4").stat().st_size > 1000
    assert (tmp_path / "out" / "recording.rrd").stat().st_size > 1000
    video = [o for c in nb.cells for o in c.get("outputs", []) if "text/html" in o.get("data", {})]
    assert any("<video" in o["data"]["text/html"] for o in video), "the video is not inline"
