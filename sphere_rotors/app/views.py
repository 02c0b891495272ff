"""How a run is shown: the colours of the manoeuvre parts (Fig. 6), the Rerun blueprint the
viewer opens on, its cameras, and the description text of the scenario and its results."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import ArrayLike, NDArray

from ..io.markdown import fmt, table
from ..planning.schema import options_of
from ..planning.state import STATE_NAMES, state_labels
from ..simulation.scenario import SECTIONS
from ..simulation.trace import Trace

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
    "hold": (0, 170, 170),
}


def piece_kinds(trace: Trace) -> NDArray[np.str_]:
    """Kind of plan piece of every trace sample (see :data:`PART_COLOURS`)."""
    parts = np.asarray(trace.segment_part).astype(str)
    seg = np.clip(np.asarray(trace.segment), 0, max(len(parts) - 1, 0))
    part = parts[seg] if len(parts) else np.full(len(trace), "trivial_start")
    kinds = part.astype("<U13")
    pos = part == "position"
    kinds[pos] = np.where(np.asarray(trace.piece)[pos] == 0, "position_a", "position_b")
    return kinds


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
    "hold": "closed loop: station keeping at the goal ([feedback] hold_time)",
}
STATE_LABELS = state_labels()


#: The realisability measures of the recording (``plots/realisability/<name>``, from the checks'
#: series): label, unit and the report's key of the gate drawn with it. They are logged as
#: log₁₀ of the value: they span decades and Rerun's plots have no log axis.
MEASURES: dict[str, tuple[str, str, str | None]] = {
    "error_to_plan": ("error to plan, largest coordinate", "rad or m", "run_tolerance"),
    "slip_speed": ("slip speed of the contact point", "m/s", "slip_tolerance"),
    "momentum_drift": ("angular momentum drift about the contact point", "relative", None),
    "realisability_residual": ("realisability residual n3·Jω/|Jω|", "relative", None),
}
#: The convergence series (``plots/convergence/<part>``): the planner's error after each
#: steering iteration, log₁₀ as well.
CONVERGENCE: dict[str, tuple[str, str]] = {
    "heading": ("heading: |ψ − ψ goal|", "rad"),
    "position": ("position: distance to the goal", "m"),
}

#: The plots hide their legends (their view names say what the colours are), so that no legend
#: covers data.
NO_LEGEND = rrb.PlotLegend(visible=False)


def measure_label(name: str) -> str:
    """The plot title of a realisability measure: ``log₁₀ slip speed ... [m/s]``."""
    label, unit, gate = MEASURES[name]
    return f"log₁₀ {label} [{unit}]" + (" (grey: its gate)" if gate else "")


def whole_run_axis(duration: float | None) -> dict[str, Any]:
    """Keyword arguments of a ``TimeSeriesView`` that show the whole run on ``sim_time``.

    The query range is the whole timeline and the x axis opens on [0, ``duration``] (without it
    the viewer opens on a window around the time cursor, i.e. the run's last minute).
    """
    whole = rrb.VisibleTimeRange(
        "sim_time", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
    out: dict[str, Any] = {"time_ranges": [whole], "plot_legend": NO_LEGEND}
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
    """Camera of the sphere view: the shell from below, 72° under its equator, where the contact
    paths near the south pole are (seen face on, not as a band), with the singular equator as
    the rim. From (−x, −y) the x axis points to the right and the y axis to the left, so their
    labels do not overlap."""
    el, az = math.radians(-72.0), math.radians(-135.0)
    d = 2.6 * R
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=[d * math.cos(el) * math.cos(az), d * math.cos(el) * math.sin(az),
                  d * math.sin(el)],
        look_target=[0.0, 0.0, -0.3 * R], eye_up=[0.0, 0.0, 1.0],
    )  # fmt: skip


#: The tabs of the plots, in order (``blueprint(active_tab=...)`` indexes them); short, so
#: that all of them fit the tab bar at 1280×800.
TABS = ("State", "Rotor speeds", "Realisability", "Convergence", "Scenario")


def blueprint(
    duration: float | None = None,
    extent: ArrayLike | None = None,
    R: float = 1.0,
    *,
    active_tab: int = 0,
) -> rrb.Blueprint:
    """The layout the viewer opens on: world and sphere views left, the plots in tabs right (the
    state, Figs. 4-5, first).

    Parameters
    ----------
    duration : float, optional
        Length of the run [s of sim_time]: the time series open on the whole run.
    extent : (2, 2) array, optional
        ``[[x_min, y_min], [x_max, y_max]]`` of the contact paths: the 3-D camera frames them.
    R : float
        Sphere radius [m].
    active_tab : int
        The tab shown first (:data:`TABS`).
    """
    axis = whole_run_axis(duration)
    state_views = [
        rrb.TimeSeriesView(origin=f"plots/state/{n}",
                           name=label + (" (grey: planned, orange: MuJoCo)" if j == 0 else ""),
                           **axis)
        for j, (n, label) in enumerate(zip(STATE_NAMES, STATE_LABELS, strict=True))
    ]  # fmt: skip
    measure_views = [
        rrb.TimeSeriesView(origin=f"plots/realisability/{n}", name=measure_label(n), **axis)
        for n in MEASURES
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin="world", name="World: robot and contact path on the plane",
                    eye_controls=world_eye(extent, R),
                ),
                rrb.Spatial3DView(origin="sphere",
                                  name="Contact path on the sphere (shell frame, from below)",
                                  eye_controls=sphere_eye(R)),
                row_shares=[3, 2],
            ),
            rrb.Tabs(
                # One column: at 1280×800 every plot keeps the width its time axis labels need.
                rrb.Grid(*state_views, name=TABS[0], grid_columns=1),
                rrb.Vertical(
                    *(rrb.TimeSeriesView(
                        origin=f"plots/rotor_speed/{pair}",
                        name=f"Rotor pair {pair} [rad/s] (grey: commanded, colour: measured)",
                        **axis) for pair in ("x", "y")),
                    name=TABS[1],
                ),
                rrb.Grid(*measure_views, name=TABS[2], grid_columns=1),
                rrb.Vertical(
                    rrb.TimeSeriesView(
                        origin="plots/convergence",
                        # Short: at 1280×800 a longer title is cut before its colour key.
                        name="log₁₀ error after each iteration (green: heading [rad], "
                             "red: position [m])",
                        **axis,
                    ),
                    name=TABS[3],
                ),
                rrb.TextDocumentView(origin="description", name=TABS[4]),
                active_tab=active_tab,
            ),
            column_shares=[1, 1],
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
        ol = report.get("open_loop")
        if isinstance(ol, Mapping) and ol.get("max_error"):
            lines.append(f"- open loop: drifted {fmt(max(ol['max_error']), '.3g')} from the plan "
                         "(every other gate passed); the run shown is the plan tracked with "
                         "LQR")  # fmt: skip
    lines += ["", "## Colours (Fig. 6)", ""]
    for kind in ("trivial_start", "heading", "position_a", "position_b", "optimal", "cruise"):
        r, g, b = PART_COLOURS[kind]
        lines.append(f"- rgb({r}, {g}, {b}): {PART_LABELS[kind]}")
    lines.append("- thin lines: planned; thick lines: simulated in MuJoCo")
    return "\n".join(lines)
