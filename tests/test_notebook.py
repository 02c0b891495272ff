"""examples/quickstart.ipynb runs from top to bottom (plan, play, check, plot, video, recording in
Rerun's notebook viewer), and is stored with its outputs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parent.parent / "examples" / "quickstart.ipynb"
#: The output type of a Jupyter widget (Rerun's notebook viewer is one).
WIDGET = "application/vnd.jupyter.widget-view+json"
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
    assert "converged" in outputs and "passed: True" in outputs
    assert (tmp_path / "out" / "video.mp4").stat().st_size > 1000
    assert (tmp_path / "out" / "recording.rrd").stat().st_size > 1000
    data = [
        o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
    ]
    assert any("<video" in d.get("text/html", "") for d in data), "the video is not inline"
    assert any("image/png" in d for d in data), "the plot is not inline"
    # Rerun's notebook viewer (a Jupyter widget), not an IFrame of a web viewer.
    assert any(WIDGET in d for d in data), "no Rerun notebook viewer"
    assert not any("<iframe" in d.get("text/html", "") for d in data)


def test_quickstart_notebook_is_stored_with_its_outputs():
    """The repository's copy shows its results without running (plots, video, printed checks)."""
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.get("outputs") for c in code[1:]), "a cell has no stored output"
    errors = [o for c in code for o in c.outputs if o.get("output_type") == "error"]
    assert not errors, errors
    data = [o.get("data", {}) for c in code for o in c.outputs]
    assert any("image/png" in d for d in data) and any(
        "<video" in d.get("text/html", "") for d in data
    )
    text = "".join(o.get("text", "") for c in code for o in c.outputs)
    assert "converged" in text and "passed: True" in text
