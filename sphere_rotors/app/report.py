"""The run report: ``report.md`` from the run's record (``PipelineResult.to_dict()``, also
``report.json``), section by section, and the figure of the limit that binds the time plan.

Numbers carry units and at most four significant digits (:func:`~sphere_rotors.io.markdown.fmt`);
keys the report does not know are listed at the end as they are.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..io.atomic import write_atomic
from ..io.markdown import fmt, table
from ..planning.planner import PLANNER_LABELS
from ..planning.results import figure_of, figures_of
from ..planning.state import STATE_SYMBOLS, STATE_UNITS
from ..planning.timing.limits import LIMITS
from ..planning.timing.time_plan import LAW_LABELS, TimePlan, motion_seconds
from ..simulation.pipeline import PipelineResult
from ..simulation.reports import CheckReport

#: Figures of the physics checks with their label and unit (the checks' declarations), in the
#: order they are listed.
_MEASURES = tuple((f.key, f.help, f.unit) for f in (figure_of(CheckReport, k) for k in (
    "slip_max", "slip_rms", "momentum_drift", "momentum_scale", "realisability_residual")))  # fmt: skip
#: The slip's figure (key and unit) and the unit of the correction's bar (their declarations).
_SLIP = figure_of(CheckReport, "slip_max")
_CORRECTION_UNIT = figure_of(CheckReport, "correction_gate").unit
#: Per-coordinate rows of the error table.
_COORD_ROWS = (
    ("final_error", "final error to plan"),
    ("max_error", "max error to plan"),
    ("fidelity_error", "model fidelity (max)"),
    ("goal_error", "error to goal"),
)
_MODEL_UNITS = {f.key: f.unit for f in PipelineResult.MODEL}
#: Keys the sections below write (the others go to "Other").
_KNOWN = {"scenario", "passed", "status", "cause", "physically_possible", "physical_note", "plan",
          "checks_passed", "playback", "model", "closed_loop", "time_plan", "executed_duration", "motion_duration",
          "final_state", "limits", "open_loop_reached", "open_loop", "attribution",
          } | {f.key for f in figures_of(CheckReport)} | {k for k, _ in _COORD_ROWS}  # fmt: skip


def _coordinates(label: str, values: Any) -> list[Any]:
    cells = [fmt(float(v)) for v in values] if isinstance(values, list | tuple) else ["-"] * 5
    return [label, *cells]


def _verdict(r: dict) -> list[str]:
    """The verdict, why not, and the physical caveat."""
    tol, ftol = r.get("tolerance"), r.get("fidelity_tolerance")
    if r.get("passed"):
        lines = [f"**Verdict: PASSED.** MuJoCo ended within {fmt(tol)} of the plan in every "
                 f"coordinate and the rolling was the reduced model's to within {fmt(ftol)} over "
                 "the whole run."]  # fmt: skip
    else:
        lines = [f"**Verdict: FAILED**. Cause: {r.get('cause') or 'see the checks below'}."]
        if r.get("attribution"):  # play --attribute: the runs without one fault at a time
            lines += ["", f"Fault attribution: {r['attribution']['line']}."]
        symptoms = r.get("symptoms") or r.get("reasons") or []
        if symptoms:
            lines += ["", "What MuJoCo measured:", "", *(f"- {s}" for s in symptoms)]
    if r.get("physically_possible") is False:
        lines += ["", "> **Physical caveat:** this robot is not physically possible as modelled: "
                      f"{r.get('physical_note', '')}"]  # fmt: skip
    return lines


def _facts(r: dict) -> list[str]:
    """One sentence: the plan's status, the playback's and how it was timed."""
    pb = r.get("playback") or {}
    plan = r.get("plan") or {}
    by = PLANNER_LABELS.get(plan.get("planner", ""))
    facts = [f"plan {plan['status']}" + (f" by {by}" if by else "")] if "status" in plan else []
    if pb:
        facts.append(f"playback {pb.get('status')} ({pb.get('message')})")
        tp = r.get("time_plan")
        motion = r.get("motion_duration")
        motion = "" if motion is None else f" ({_motion(motion)} s of motion)"
        if isinstance(tp, dict) and tp.get("law") == "optimal":
            facts.append(f"executed with the time-optimal timing of the path{motion}")
        elif pb.get("time_scale") is not None:
            facts.append(f"played {fmt(pb['time_scale'])}× slower than planned{motion}")
    text = "; ".join(facts)
    return [text[:1].upper() + text[1:] + "."] if facts else []


def _errors(r: dict) -> list[str]:
    """The errors per coordinate, with units."""
    rows = [_coordinates(label, r[k]) for k, label in _COORD_ROWS if k in r]
    if not rows:
        return []
    header = ["", *(f"{s} [{u}]" for s, u in zip(STATE_SYMBOLS, STATE_UNITS, strict=True))]
    model = r.get("fidelity_model")  # the plant's CoM is off its centre: not the driftless model
    against = f" Model fidelity: against the {model}." if model else ""
    return ["## Errors per coordinate", "", *table(header, rows, "l" + "r" * 5), "",
            f"Tolerances: final error {fmt(r.get('tolerance'))}, fidelity "
            f"{fmt(r.get('fidelity_tolerance'))} (every coordinate; x, y in units of R)."
            + against]  # fmt: skip


def _physics(r: dict) -> list[str]:
    """The physics checks' figures."""
    rows = [(label, fmt(r[k]), unit) for k, label, unit in _MEASURES if k in r]
    if not rows:
        return []
    model = r.get("momentum_model")  # the plant's CoM is off its centre: gravity's impulse out
    note = ["", f"Momentum drift: against the {model}."] if model else []
    return ["## Physics checks", "", *table(("measure", "value", "unit"), rows, "lrl"), *note]


def _limits(r: dict) -> list[str]:
    """What the played commands asked of each limit of the robot, against the limit itself."""
    uses = [u for u in r.get("limits") or [] if isinstance(u, dict)]
    if not uses:
        return []
    rows = []
    for u in uses:
        unit = f" {u['unit']}" if u.get("unit") else ""
        over = ("-" if u.get("first_over") is None
                else f"from t = {fmt(u['first_over'])} s for {fmt(u.get('seconds_over'))} s")  # fmt: skip
        rows.append((u["limit"] + (f" (pair {u['pair']})" if u.get("pair") else ""),
                     f"{fmt(u.get('peak'))}{unit}", f"{fmt(u.get('at'))} s",
                     f"{fmt(u.get('allowed'))}{unit}", f"{fmt(u.get('bound'))}{unit}", over))  # fmt: skip
    return ["## What the commands asked of the robot", "",
            *table(("limit", "largest demand", "at", "allowed", "with the margin",
                    "beyond the allowed"), rows, "lrrrrl"), "",
            "Demands of the played commands on the reduced model with the robot's own k, c: "
            "friction R|ω̇_h|/g against μ, rotor pair speed against ctrlrange, rotor pair torque "
            "Jr|q̈ + ω̇| against forcerange; a time plan keeps to the margin's share of each."]  # fmt: skip


def _playback(r: dict) -> list[str]:
    """The MuJoCo run: steps, and whatever else the playback reports."""
    pb = r.get("playback") or {}
    if not pb:
        return []
    lines = ["## Playback", ""]
    steps, dt = pb.get("steps"), pb.get("dt")
    if isinstance(steps, int) and isinstance(dt, int | float):
        lines.append(f"- {steps} steps of {fmt(dt)} s ({fmt(steps * dt)} s simulated)")
    for k, v in pb.items():
        if k not in ("status", "message", "time_scale", "steps", "dt"):
            lines.append(f"- {k.replace('_', ' ')}: {fmt(v)}{' m' if k == 'rest_height' else ''}")
    if "final_state" in r:
        lines.append(f"- final state (ϑ, ϕ, ψ, x, y): {fmt(r['final_state'])}")
    return lines


def _model(r: dict) -> list[str]:
    """The model's parameters (and its physical note when it is possible)."""
    model = r.get("model") or {}
    if not model:
        return []
    header = [k if _MODEL_UNITS.get(k, "1") == "1" else f"{k} [{_MODEL_UNITS[k]}]" for k in model]
    lines = ["## Model", "", *table(header, [[fmt(v) for v in model.values()]], "r" * len(model))]
    note = r.get("physical_note")
    if r.get("physically_possible") is not False and note and note != "ok":
        lines.append(f"\nPhysical realisability of the model: {note}.")
    return lines


def _time_plan_and_gates(r: dict) -> list[str]:
    """How the path was timed, which limit binds, and the gates."""
    lines: list[str] = []
    tp = r.get("time_plan")
    if isinstance(tp, dict):
        uni = tp.get("uniform") or {}
        shares = tp.get("binding_shares") or {}
        lines += ["## Time plan and gates", "", f"- timing: {tp.get('message')}",
                  f"- executed: {_motion(tp.get('executed_duration'))} s of motion (uniform factor "
                  f"{fmt(uni.get('scale'))}: {fmt(uni.get('duration'))} s)"]  # fmt: skip
        if shares:
            lines.append("- binding limit, share of the time: "
                         + ", ".join(f"{k} {100 * v:.0f} %" for k, v in shares.items()))  # fmt: skip
        lines.append("- binding limit over time: binding.png (series in report.json)")
    if "friction_demand_max" in r:
        lines.append(f"- gates: error to plan ≤ {fmt(r.get('run_tolerance'))} at every sample, "
                     f"slip ≤ {fmt(r.get('slip_tolerance'))} {_SLIP.unit}, measured friction demand "
                     f"{fmt(r.get('friction_demand_max'))} ≤ {fmt(r.get('friction_gate'))} μ "
                     f"(μ = {fmt(r.get('mu'))}), measured actuator force "
                     f"{fmt(r.get('actuator_force_max'))} ≤ {fmt(r.get('force_gate'))} × "
                     f"forcerange{_correction(r)}: "
                     f"{'passed' if r.get('gates_passed') else 'failed'}")  # fmt: skip
    return lines


def _motion(seconds: Any) -> str:
    """Seconds of motion as every report prints them (``-`` when missing)."""
    return motion_seconds(seconds) if isinstance(seconds, int | float) else "-"


def _correction(r: dict) -> str:
    """The correction gate's clause of a tracked run ("" for an open-loop one)."""
    c = r.get("correction_max")
    if not isinstance(c, int | float) or c != c:  # None (strict JSON) or NaN: open loop
        return ""
    return f", LQR correction {fmt(c)} ≤ {fmt(r.get('correction_gate'))} {_CORRECTION_UNIT}"


def _open_loop(r: dict) -> list[str]:
    """The open-loop run that drifted, when the judged run is the tracked one."""
    ol = r.get("open_loop")
    if not isinstance(ol, dict):
        return []
    lines = ["## Open loop", "",
             "The open-loop run failed by its error to plan alone (every other gate passed), so "
             "the run above is the same plan tracked with LQR ([simulation] track_drift)."]  # fmt: skip
    lines += [f"- {s}" for s in ol.get("symptoms", [])]
    rows = [_coordinates(label, ol[key]) for key, label in
            (("final_error", "final error to plan"), ("max_error", "max error to plan"))
            if key in ol]  # fmt: skip
    if rows:
        lines += ["", *table(["", *STATE_SYMBOLS], rows, "l" + "r" * 5)]
    return lines


def _closed_loop(r: dict) -> list[str]:
    """The closed loop's outcome and its error to the goal."""
    cl = r.get("closed_loop")
    if not isinstance(cl, dict):
        return []
    it = cl.get("iterations")
    count = (f"{it.get('plans')} plans, {it.get('stretches')} stretches"
             if isinstance(it, dict) else f"{it} iterations")  # fmt: skip
    lines = ["## Closed loop", "",
             f"- {'passed' if cl.get('passed') else 'failed'}: {cl.get('status')} "
             f"({cl.get('message')}), {count}"]  # fmt: skip
    if "tracking_error" in cl:
        lines.append(f"- gates: tracking error ≤ {fmt(cl.get('tracking_tolerance'))} at every "
                     f"sample, slip {fmt(cl.get(_SLIP.key))} {_SLIP.unit}, measured friction demand "
                     f"{fmt(cl.get('friction_demand_max'))}: "
                     f"{'passed' if cl.get('gates_passed') else 'failed'}")  # fmt: skip
    if "goal_error" in cl:
        rows = [_coordinates("error to goal", cl["goal_error"])]
        if "tracking_error" in cl:
            rows.append(_coordinates("tracking error (max)", cl["tracking_error"]))
        if "final_state" in cl:
            rows.append(_coordinates("final state", cl["final_state"]))
        if (cl.get("hold_time") or 0) > 0 and "hold_error" in cl:
            rows.append(_coordinates("error to goal, hold (max)", cl["hold_error"]))
        lines += ["", *table(["", *STATE_SYMBOLS], rows, "l" + "r" * 5)]
    if (cl.get("hold_time") or 0) > 0:
        held = cl.get("hold_max_error")
        bar = cl.get("verdict_tolerance", cl.get("tolerance"))
        ok = held is not None and held <= (bar or 0)
        lines += ["", f"- hold: {fmt(cl.get('hold_time'))} s at the goal after convergence, under "
                  f"the same faults: largest error to the goal {fmt(held)} (tolerance "
                  f"{fmt(bar)}: {'held' if ok else 'lost'}), rotor speed "
                  f"headroom at the end {fmt(cl.get('hold_headroom'))}"
                  + (f"; {cl['hold_message']}" if cl.get("hold_message") else "")]  # fmt: skip
    off = cl.get("com_offset")
    if isinstance(off, dict):
        lines += ["", f"- centre-of-mass offset estimated from the hold (gravity torque = rate of "
                  f"the rotors' and shell's momentum): x, y {fmt(off.get('estimate'))} m "
                  f"(shell frame) against the plant's {fmt(off.get('truth'))} m; error "
                  f"{fmt(off.get('error'))} m over {off.get('samples')} samples"]  # fmt: skip
    est = cl.get("estimator")
    if isinstance(est, dict):
        tol = est.get("tolerance") or [None, None]
        lines += ["", f"- estimator (eskf), {est.get('samples')} estimates against the truth: "
                  f"error angle RMS {fmt(est.get('attitude_rms'))} rad (p99 "
                  f"{fmt(est.get('attitude_p99'))}), distance RMS {fmt(est.get('position_rms'))} "
                  f"m (p99 {fmt(est.get('position_p99'))}); the sensors' own "
                  f"{fmt(est.get('raw_attitude_rms'))} rad, {fmt(est.get('raw_position_rms'))} m; "
                  f"gyro bias error {fmt(est.get('bias_error'))} rad/s, mean NEES "
                  f"{fmt(est.get('nees_mean'))} (8: consistent)",
                  f"- a goal test on the estimate adds up to {fmt(tol[0])} rad and {fmt(tol[1])} m "
                  f"(p99 over this run) to the true error; goal tolerance "
                  f"{fmt(cl.get('tolerance'))} on the estimate, the truth judged at "
                  f"{fmt(cl.get('verdict_tolerance'))} (+ {fmt(cl.get('estimate_margin'))}, the "
                  "filter's p99 at rest at these sensor levels, known before the run)"]  # fmt: skip
    return lines


def _other(r: dict) -> list[str]:
    """Keys no section knows, as they are."""
    other = {k: v for k, v in r.items() if k not in _KNOWN}
    if not other:
        return []
    lines = ["## Other", ""]
    for k, v in other.items():
        if isinstance(v, dict):
            lines.append(f"- {k}: " + ", ".join(f"{kk} {fmt(vv)}" for kk, vv in v.items()))
        elif isinstance(v, list):
            lines.append(f"- {k}: " + (", ".join(fmt(x) for x in v) if v else "none"))
        else:
            lines.append(f"- {k}: {fmt(v)}")
    return lines


#: The sections after the verdict, in order.
_SECTIONS: tuple[Callable[[dict], list[str]], ...] = (
    _facts, _errors, _physics, _limits, _playback, _model, _time_plan_and_gates, _open_loop,
    _closed_loop, _other,
)  # fmt: skip


def report_markdown(report: dict, name: str) -> str:
    """The run report as Markdown: the verdict and any physical caveat first, then the errors
    per coordinate, the physics checks, the playback, the model, the time plan and the gates,
    the closed loop, and the keys no section knows."""
    lines = [f"# Realisability report: {name}", "", *_verdict(report)]
    for section in _SECTIONS:
        body = section(report)
        if body:
            lines += ["", *body]
    return "\n".join(lines) + "\n"


def plot_binding(tp: TimePlan, path: str | Path) -> Path:
    """PNG of demand over the time plan's bound (margin × limit) for each limit along the
    executed motion, with a strip above that marks which limit binds; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b = tp.binding
    # The strip of the binding limit gets its own axes above the curves, labelled, so that no
    # tick label or legend shares its place.
    fig, (top, ax) = plt.subplots(2, 1, figsize=(9, 3.4), dpi=110, sharex=True,
                                  height_ratios=(1, 7), layout="constrained")  # fmt: skip
    colours = ("tab:red", "tab:blue", "tab:green")
    for i, (name, col) in enumerate(zip(LIMITS, colours, strict=True)):
        if b.t.size:
            ax.plot(b.t, b.ratio[:, i], color=col, lw=0.8, label=name)
    if b.t.size:
        act = b.active
        for i, col in enumerate(colours):
            top.fill_between(b.t, 0.0, 1.0, where=act == i, color=col, step="post", lw=0)
    top.set_ylim(0, 1)
    top.set_yticks([])
    top.set_ylabel("binds", rotation=0, ha="right", va="center")
    top.tick_params(axis="x", bottom=False)
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("demand / (margin × limit)")
    top.set_title(
        f"{LAW_LABELS.get(tp.law, tp.law)} time plan: {motion_seconds(tp.executed_duration)} s "
        f"(uniform factor {tp.uniform.scale:g}: {tp.uniform.scale * tp.source.duration:.1f} s)"
    )
    if b.t.size:
        fig.legend(loc="outside right center", fontsize=8, title="limit", title_fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    p = Path(path)
    write_atomic(p, buf.getvalue())
    return p
