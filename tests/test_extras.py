"""A missing optional dependency is a clear error naming its extra (exit 2 on the CLI), found
before any work. The real install without extras is tried by ``make wheel-check``."""

from __future__ import annotations

import functools
import sys

import pytest

from sphere_rotors.cli import main
from sphere_rotors.extras import EXTRAS, MissingExtraError, require
from sphere_rotors.planning import controllability


def _hide(monkeypatch, *modules: str) -> None:
    """Make ``import m`` fail for each module (and its submodules) as if it were not installed."""
    for name in list(sys.modules):
        if any(name == m or name.startswith(m + ".") for m in modules):
            monkeypatch.delitem(sys.modules, name)
    for m in modules:
        monkeypatch.setitem(sys.modules, m, None)


def test_require_names_the_extra_and_the_missing_module(monkeypatch):
    for extra in EXTRAS:
        require(extra)  # the dev install has every extra
    _hide(monkeypatch, "sympy")
    with pytest.raises(MissingExtraError) as info:
        require("symbolic", "the analysis")
    assert info.value.extra == "symbolic" and info.value.name == "sympy"
    assert str(info.value).startswith("the analysis comes with the 'symbolic' extra")
    assert "pip install 'sphere_rotors[symbolic]'" in str(info.value)
    with pytest.raises(ValueError, match="unknown extra 'nope'"):
        require("nope")


def test_analyze_without_sympy_exits_2_naming_the_extra(monkeypatch, capsys):
    # A fresh cache, so that the brackets are derived (and sympy imported) in this test; the
    # module's own cache comes back afterwards.
    fresh = functools.cache(controllability._bracket_functions.__wrapped__)
    monkeypatch.setattr(controllability, "_bracket_functions", fresh)
    _hide(monkeypatch, "sympy")
    assert main(["analyze", "--state", "0,0,0,0,0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: the controllability analysis comes with the 'symbolic' extra")
    assert "Traceback" not in err


def test_play_with_video_but_without_the_video_extra_exits_2_before_any_work(
    monkeypatch, capsys, tmp_path
):
    _hide(monkeypatch, "mediapy")
    out = tmp_path / "run"
    assert main(["play", "large_heading", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: video.mp4 (or play --no-video) comes with the 'video' extra")
    assert "sphere_rotors[video]" in err and not out.exists()


def test_campaign_without_dask_exits_2_and_writes_nothing(monkeypatch, capsys, tmp_path):
    _hide(monkeypatch, "dask", "distributed")
    out = tmp_path / "campaign"
    assert main(["campaign", "example", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "comes with the 'campaign' extra" in err and "sphere_rotors[campaign]" in err
    assert not out.exists()
