"""How a run is shown: the colours of the manoeuvre parts (Fig. 6), the Rerun blueprint the
viewer opens on, its cameras, and the description text of the scenario and its results."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import ArrayLike

from ..planning.schema import options_of
from ..planning.state import STATE_NAMES, state_labels
from ..simulation.scenario import SECTIONS
from .markdown import fmt, table

#: Fig. 6 colours, RGB.
PART_COLOURS: dict[str, tuple[int, int, int]] = {
    "trivial_start": (140, 140, 140),
    "trivial_end": (140, 140, 140),
    "pole_roll": (140, 140, 140),
    "heading": (20, 160, 40),
    "position_a": (220, 40, 40),
    "position_b": (40, 90, 230),
    "optimal": (230, 140, 20),
    "cruise": (150, 60, 200),
}
#: Labels of the piece kinds (legend in the description).
PART_LABELS: dict[str, str] = {
    "trivial_start": "trivial roll to the south pole",
    "trivial_end": "trivial roll to the goal",
    "pole_roll": "closed loop: roll back to the south pole",
    "heading": "heading iterations",
    "position_a": "position circle a, (43)-(44)",
    "position_b": "position circle b, (45)-(46)",
    "optimal": "minimum-time motion (launch and landing, through the singular line)",
    "cruise": "minimum-time motion: straight roll by whole turns at the rotor speed limit",
}
STATE_LABELS = state_labels()


#: Legend corner of the time series: the runs converge to the goal (0 in the shipped scenarios)
#: on the right, so the upper right corner is where the curves are not.
LEGEND = rrb.PlotLegend(corner=rrb.Corner2D.RightTop, visible=True)


def whole_run_axis(duration: float | None) -> dict[str, Any]:
    """Keyword arguments of a ``TimeSeriesView`` that show the whole run on ``sim_time``.

    The query range is the whole timeline and the x axis opens on [0, ``duration``] (without it
    the viewer opens on a window around the time cursor, i.e. the run's last minute).
    """
    whole = rrb.VisibleTimeRange(
        "sim_time", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
    out: dict[str, Any] = {"time_ranges": [whole], "plot_legend": LEGEND}
    if duration is not None and duration > 0:
        out["axis_x"] = rrb.TimeAxis(
            view_range=rr.TimeRange(
                start=rrb.TimeRangeBoundary.absolute(seconds=0.0),
                end=rrb.TimeRangeBoundary.absolute(seconds=float(duration)),
            )
        )
    return out


def world_eye(extent: ArrayLike | None, R: float = 1.0) -> rrb.EyeControls3D:
    """Orbital camera of the world view framed on the contact paths.

    ``extent`` is ``[[x_min, y_min], [x_max, y_max]]`` of the paths on the plane. The camera looks
    at the middle of the paths from the south-east, 50° above the floor, at a distance that makes
    the paths' bounding circle (plus the sphere) fill about two thirds of a 45° field of view.
    """
    if extent is None:
        return rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital)
    lo, hi = np.asarray(extent, dtype=float)
    centre = np.r_[(lo + hi) / 2.0, 0.0]
    radius = 0.5 * float(np.hypot(*(hi - lo))) + R
    distance = radius / math.tan(math.radians(45.0 / 2.0)) / 1.3
    el, az = math.radians(50.0), math.radians(-60.0)
    direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital, position=centre + distance * direction,
        look_target=centre, eye_up=[0.0, 0.0, 1.0],
    )  # fmt: skip


def sphere_eye(R: float = 1.0) -> rrb.EyeControls3D:
    """Camera of the sphere view: the shell from the side and a little below, where the contact
    paths near the south pole are, with the singular equator in view. From (−x, −y) the x axis
    points to the right and the y axis to the left, so their labels do not overlap."""
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital, position=[-2.0 * R, -2.0 * R, -1.0 * R],
        look_target=[0.0, 0.0, -0.35 * R], eye_up=[0.0, 0.0, 1.0],
    )  # fmt: skip


def blueprint(
    duration: float | None = None, extent: ArrayLike | None = None, R: float = 1.0
) -> rrb.Blueprint:
    """The layout the viewer opens on: world and sphere views left, plots and description right.

    Parameters
    ----------
    duration : float, optional
        Length of the run [s of sim_time]: the time series open on the whole run.
    extent : (2, 2) array, optional
        ``[[x_min, y_min], [x_max, y_max]]`` of the contact paths: the 3-D camera frames them.
    R : float
        Sphere radius [m].
    """
    axis = whole_run_axis(duration)
    state_views = [
        rrb.TimeSeriesView(origin=f"plots/state/{n}", name=label, **axis)
        for n, label in zip(STATE_NAMES, STATE_LABELS, strict=True)
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin="world", name="World: robot and contact path on the plane",
                    eye_controls=world_eye(extent, R),
                ),
                rrb.Spatial3DView(origin="sphere", name="Contact path on the sphere (shell frame)",
                                  eye_controls=sphere_eye(R)),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.Tabs(
                    rrb.Grid(*state_views, name="State (Figs. 4-5)", grid_columns=2),
                    rrb.Vertical(
                        rrb.TimeSeriesView(origin="plots/rotor_speed/x",
                                           name="Rotor pair x [rad/s]", **axis),
                        rrb.TimeSeriesView(origin="plots/rotor_speed/y",
                                           name="Rotor pair y [rad/s]", **axis),
                        name="Rotor speeds",
                    ),
                    rrb.TimeSeriesView(origin="plots/realisability", name="Realisability", **axis),
                    rrb.TimeSeriesView(
                        origin="plots/convergence", name="Convergence per iteration",
                        time_ranges=None, plot_legend=LEGEND,
                    ),
                    active_tab=0,
                ),
                rrb.TextDocumentView(origin="description", name="Scenario"),
                row_shares=[3, 1],
            ),
            column_shares=[3, 2],
        ),
        # The views get the window: the blueprint tree and the selection panel start collapsed.
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        collapse_panels=False,
    )  # fmt: skip


def description_markdown(
    *,
    scenario: Any = None,
    plan_summary: Mapping[str, Any] | None = None,
    report: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> str:
    """Markdown of the scenario, its parameters and the run's results."""
    lines: list[str] = []
    if scenario is not None:
        lines += [f"# {scenario.name}", "", scenario.description or "", ""]
        rows = [[label, *(fmt(v, ".4g") for v in state)]
                for label, state in (("start", scenario.start), ("goal", scenario.goal))]  # fmt: skip
        lines += table(["", "ϑ", "ϕ", "ψ", "x", "y"], rows)
        lines += ["", "## Settings", ""]
        for section, cls in SECTIONS.items():
            obj = getattr(scenario, section)
            items = ", ".join(f"{o.name} = {fmt(getattr(obj, o.attr), '.6g')}"
                              for o in options_of(cls))  # fmt: skip
            lines.append(f"- **{section}**: {items}")
    if extra:
        for k, v in extra.items():
            lines.append(f"- **{k}**: {fmt(v, '.6g')}")
    if plan_summary:
        lines += ["", "## Plan", ""]
        lines.append(f"- status: {plan_summary.get('status')} — {plan_summary.get('message', '')}")
        if "params" in plan_summary:
            lines.append(f"- planner parameters: {fmt(dict(plan_summary['params']), '.6g')}")
        lines.append(f"- duration: {fmt(plan_summary.get('duration'), '.6g')} s")
        for p in plan_summary.get("parts", []):
            lines.append(f"  - {p['name']}: {p['iterations']} iterations, {p['duration']:.3f} s")
        lines.append(f"- final error to goal (plan): {fmt(plan_summary.get('final_error'), '.6g')}")
    if report:
        lines += ["", "## Checks", ""]
        for k, v in report.items():
            if isinstance(v, int | float | str | bool) or v is None:
                lines.append(f"- {k}: {fmt(v, '.6g')}")
    lines += ["", "## Colours (Fig. 6)", ""]
    for kind in ("trivial_start", "heading", "position_a", "position_b", "optimal", "cruise"):
        r, g, b = PART_COLOURS[kind]
        lines.append(f"- rgb({r}, {g}, {b}): {PART_LABELS[kind]}")
    lines.append("- thin lines: planned; thick lines: simulated in MuJoCo")
    return "\n".join(lines)
