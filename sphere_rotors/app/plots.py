"""The time series of a recording: the state and the rotor speeds (planned or commanded, and
simulated), the realisability measures and the planner's convergence, both as log₁₀ (they
span decades and Rerun's plots have no log axis), under ``plots/`` (see
:mod:`sphere_rotors.app.recording`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import rerun as rr
from numpy.typing import ArrayLike, NDArray

from ..planning.state import STATE_NAMES
from ..simulation.trace import Trace
from .views import CONVERGENCE, MEASURES, PART_COLOURS

ROTOR_NAMES = ("x", "y")
_PLANNED_COLOUR = (110, 110, 110)
_SIMULATED_COLOUR = (230, 120, 20)
_COMMANDED_COLOUR = (110, 110, 110)
_MEASURED_COLOURS = ((220, 100, 20), (30, 120, 220))
_GATE_COLOUR = (150, 150, 150)


def decimation_indices(t: NDArray[np.float64], rate: float | None) -> NDArray[np.intp]:
    """Indices of the samples nearest to a uniform grid of ``rate`` Hz (first and last kept)."""
    n = t.shape[0]
    if rate is None or n < 2:
        return np.arange(n)
    grid = np.arange(t[0], t[-1], 1.0 / rate)
    idx = np.searchsorted(t, grid, side="left").clip(0, n - 1)
    return np.unique(np.concatenate([idx, [n - 1]]))


def log_series_styles(rec: rr.RecordingStream) -> None:
    """Colours and names of the planned and simulated series."""

    def style(path: str, colour: tuple[int, int, int], name: str) -> None:
        rec.log(path, rr.SeriesLines(colors=colour, widths=1.5, names=name), static=True)

    for n in STATE_NAMES:
        style(f"plots/state/{n}/planned", _PLANNED_COLOUR, "planned")
        style(f"plots/state/{n}/simulated", _SIMULATED_COLOUR, "MuJoCo")
    for j, pair in enumerate(ROTOR_NAMES):
        style(f"plots/rotor_speed/{pair}/commanded", _COMMANDED_COLOUR, "commanded")
        style(f"plots/rotor_speed/{pair}/measured", _MEASURED_COLOURS[j], "measured")


def _segment_end_states(trace: Trace) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Index of the last trace sample of every segment present, and the planned state there."""
    seg = np.asarray(trace.segment)
    last = np.flatnonzero(np.r_[seg[1:] != seg[:-1], True])
    return seg[last], np.asarray(trace.planned)[last]


def log_series(
    rec: rr.RecordingStream, trace: Trace,
    measures: Mapping[str, tuple[ArrayLike, ArrayLike]] | None, rate: float | None,
    report: Mapping[str, Any] | None = None,
) -> None:  # fmt: skip
    """Time series of the state, the rotor speeds and the realisability measures (with the
    gates of ``report``)."""
    t = np.asarray(trace.t, dtype=float)
    ip = decimation_indices(t, rate)
    index = [
        rr.TimeColumn("sim_time", duration=t[ip]),
        rr.TimeColumn("iteration", sequence=np.asarray(trace.segment)[ip]),
    ]
    series = []
    for j, n in enumerate(STATE_NAMES):
        series.append((f"plots/state/{n}/planned", np.asarray(trace.planned)[ip, j]))
        series.append((f"plots/state/{n}/simulated", np.asarray(trace.state)[ip, j]))
    for j, pair in enumerate(ROTOR_NAMES):
        series.append((f"plots/rotor_speed/{pair}/commanded", np.asarray(trace.command)[ip, j]))
        series.append((f"plots/rotor_speed/{pair}/measured", np.asarray(trace.rotor_speed)[ip, j]))
    for entity, values in series:
        rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))
    end = float(t[-1]) if t.size else 0.0
    for name, (tm, vals) in (measures or {}).items():
        _log_measure(rec, name, np.asarray(tm, dtype=float), np.asarray(vals, dtype=float),
                     rate, (report or {}).get(MEASURES.get(name, ("", "", None))[2] or ""), end)  # fmt: skip


def _log10(values: NDArray[np.float64]) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """The samples a log scale can show (positive, finite) and their log₁₀."""
    keep = np.isfinite(values) & (values > 0)
    return keep, np.log10(values[keep])


def _log_measure(rec: rr.RecordingStream, name: str, t: NDArray[np.float64],
                 values: NDArray[np.float64], rate: float | None, gate: Any,
                 end: float) -> None:  # fmt: skip
    """log₁₀ of one realisability measure over ``sim_time`` (zeros are left out: a log scale
    cannot show them), and of its gate as a line over the run."""
    label, unit, _ = MEASURES.get(name, (name.replace("_", " "), "", None))
    im = decimation_indices(t, rate)
    keep, logv = _log10(values[im])
    path = f"plots/realisability/{name}"
    rec.log(path, rr.SeriesLines(names=f"log₁₀ {label} [{unit}]", widths=1.5,
                                 colors=_SIMULATED_COLOUR), static=True)  # fmt: skip
    rec.send_columns(path, indexes=[rr.TimeColumn("sim_time", duration=t[im][keep])],
                     columns=rr.Scalars.columns(scalars=logv))  # fmt: skip
    if isinstance(gate, int | float) and not isinstance(gate, bool) and gate > 0:
        rec.log(f"{path}/gate", rr.SeriesLines(names=f"gate {gate:g} {unit}", widths=1.0,
                                               colors=_GATE_COLOUR), static=True)  # fmt: skip
        rec.send_columns(f"{path}/gate",
                         indexes=[rr.TimeColumn("sim_time", duration=[0.0, max(end, 0.0)])],
                         columns=rr.Scalars.columns(scalars=[math.log10(gate)] * 2))  # fmt: skip


def convergence_series(
    trace: Trace, plan_summary: Mapping[str, Any] | None
) -> dict[str, tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]]:
    """Per steering part, its segments' indices, the sim_time at their ends and the planner's
    error after each iteration (``parts[*].errors`` of the plan's summary, matched to the
    trace's segments by part and iteration). Without a summary, the distance of each
    iteration's end state to the part's last one (the last, 0, left out)."""
    parts = np.asarray(trace.segment_part).astype(str)
    iters = np.asarray(trace.segment_iteration)
    seg_idx, end_planned = _segment_end_states(trace)
    seg = np.asarray(trace.segment)
    t_end = np.asarray(trace.t)[np.flatnonzero(np.r_[seg[1:] != seg[:-1], True])]
    errors = {p["name"]: p.get("errors") or [] for p in (plan_summary or {}).get("parts", [])}
    out: dict[str, tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]] = {}
    if not len(parts):  # an empty plan (the start is the goal): no iteration
        return out
    for part in CONVERGENCE:
        m = (seg_idx < len(parts)) & (parts[np.clip(seg_idx, 0, max(len(parts) - 1, 0))] == part)
        if not len(parts) or not m.any():
            continue
        idx, ends, t = seg_idx[m], end_planned[m], t_end[m]
        if errors.get(part):
            it = iters[idx]
            ok = it < len(errors[part])
            err = np.asarray(errors[part], dtype=float)[it[ok]]
            idx, t = idx[ok], t[ok]
        else:
            final = ends[-1]
            err = (np.abs(ends[:, 2] - final[2]) if part == "heading" else
                   np.hypot(ends[:, 3] - final[3], ends[:, 4] - final[4]))  # fmt: skip
        out[part] = (idx, t, err)
    return out


def log_convergence(
    rec: rr.RecordingStream, trace: Trace, plan_summary: Mapping[str, Any] | None
) -> None:
    """log₁₀ of the planner's error after each steering iteration, on the ``iteration``
    timeline and at the iteration's end on ``sim_time`` (the timeline the viewer opens on)."""
    for part, (idx, t, err) in convergence_series(trace, plan_summary).items():
        keep, logv = _log10(err)
        label, unit = CONVERGENCE[part]
        colour = PART_COLOURS["heading" if part == "heading" else "position_a"]
        name = f"plots/convergence/{part}"
        rec.log(name, rr.SeriesLines(colors=colour, widths=2.0, names=f"log₁₀ {label} [{unit}]"),
                static=True)  # fmt: skip
        rec.log(name, rr.SeriesPoints(colors=colour, marker_sizes=3.0,
                                      names=f"log₁₀ {label} [{unit}]"), static=True)  # fmt: skip
        rec.send_columns(
            name,
            indexes=[rr.TimeColumn("iteration", sequence=idx[keep]),
                     rr.TimeColumn("sim_time", duration=t[keep])],
            columns=rr.Scalars.columns(scalars=logv),
        )  # fmt: skip
