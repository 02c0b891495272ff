"""Test configuration: headless rendering must be chosen before anything imports mujoco; with
pytest-xdist (``make test`` runs ``-n auto --dist loadgroup``), tests that share a module- or
class-scoped fixture run on one worker, so that the fixture (a plan, a playback, a symbolic
derivation, a validation batch) is computed once, while every other test goes to whichever
worker is free."""

import os

import pytest

# MuJoCo reads MUJOCO_GL at import time; without a display only EGL (or OSMesa) works.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")
# Rerun's batcher cuts a recording into chunks every 200 ms of wall-clock time as well as by size,
# so two runs of one scenario on a loaded machine (parallel workers) hold the same data in
# different chunks and `rerun rrd compare` tells them apart. Tests cut by size only (subprocesses
# inherit it); the data logged is unchanged.
os.environ.setdefault("RERUN_FLUSH_TICK_SECS", "1e6")

#: Fixture scopes wider than a test but narrower than the session: computed once per worker.
SHARED_SCOPES = frozenset({"module", "class", "package"})


def _shared_fixture_scope(item: pytest.Item) -> str | None:
    """The module (or class) whose shared fixtures ``item`` uses, None when it uses none."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    for defs in info.name2fixturedefs.values():
        for d in defs:
            if d.scope in SHARED_SCOPES and d.baseid:  # the project's own fixtures
                return item.nodeid.split("::")[0]
    return None


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group the tests of a module that share its fixtures (``xdist_group``, for ``--dist
    loadgroup``; xdist reads the marks after this hook, and without xdist they do nothing)."""
    for item in items:
        scope = _shared_fixture_scope(item)
        if scope is not None and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(scope))
