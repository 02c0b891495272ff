"""The paper-versus-ours table of the reproduction: every number Section III-C reports, ours
beside it, whether they agree and, where they do not, the evidence for why."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

from ..io.markdown import fmt, table
from .example import (
    PAPER_ETA,
    PAPER_HEADING_ITERATIONS,
    PAPER_PART1_END_XY,
    PAPER_POSITION_ITERATIONS,
    PAPER_TOL,
    ExampleRun,
    PartMetrics,
    contraction_iterations,
)
from .sweeps import SweepPoint, convergence_intervals


@dataclass(frozen=True)
class Claim:
    """One row of the paper-versus-ours table."""

    claim: str
    paper: str
    ours: str
    agree: bool
    explanation: str = ""


def _fmt(x: float, nd: int = 3) -> str:
    """``nd`` decimals, or ``nd`` significant digits below 1e-3 (errors near the tolerance)."""
    return fmt(x, f".{nd}g" if abs(x) < 1e-3 and x != 0 else f".{nd}f")


def _heading_claims(h: PartMetrics, eta_analysis: dict) -> list[Claim]:
    """Part 1 of Section III-C: the iteration count and the end point."""
    rows: list[Claim] = []
    lo, hi = eta_analysis["eta_interval_for_five_iterations"]
    five = eta_analysis["five_iteration_etas"]
    five_txt = (
        f"in our runs η ∈ [{five[0]['eta']:.2f}, {five[-1]['eta']:.2f}] gives five iterations"
        if five
        else "no scanned η gives five iterations"
    )
    ratios = h.contraction
    rows.append(Claim(
        "Part 1: \"after five iterations\" |ψ − ψf| < 0.001 (k = 2.5, η = 0.6)",
        str(PAPER_HEADING_ITERATIONS), f"{h.iterations} (error {_fmt(h.errors[-1])})",
        h.iterations == PAPER_HEADING_ITERATIONS,
        "A constant-η law multiplies the ψ error by exactly (1 − η) per iteration in the nilpotent "
        f"approximation; from 3π/4 it needs ≥ log(0.001/(3π/4))/log(0.4) = "
        f"{eta_analysis['nilpotent_bound_real']:.2f}, i.e. "
        f"{eta_analysis['nilpotent_iterations_at_paper_eta']} iterations at η = 0.6. Our measured "
        f"per-iteration ratios on the original model are {min(ratios):.3f}–{max(ratios):.3f} "
        f"(1 − η = 0.4). Five iterations need η ∈ [{lo:.3f}, {hi:.3f}) in the approximation; "
        f"{five_txt}. So 'five' is inconsistent with η = 0.6 (or counts differently).",
    ))  # fmt: skip
    best = eta_analysis["best_match"]
    ex, ey = h.end_state[3], h.end_state[4]
    a5 = eta_analysis["state_after_five_iterations_at_paper_eta"]
    fives = "; ".join(f"η = {q['eta']:.2f}: ({q['end_x']:.2f}, {q['end_y']:.2f})" for q in five)
    expl_xy = (
        f"Coarse scan η = 0.30…1.00 step 0.01 of the first part (k = 2.5, nothing else changed): "
        f"the closest end point is ({best['end_x']:.3f}, {best['end_y']:.3f}) at η = "
        f"{best['eta']:.2f} ({best['iterations']} iterations), distance "
        f"{best['distance_to_paper']:.3f} from (1.51, 2.85). End points of the five-iteration η: "
        f"{fives or 'none'}. After five iterations at η = 0.6 we are at "
        f"({a5[3]:.3f}, {a5[4]:.3f}). "
        + (f"The paper's end point is reproduced (to {best['distance_to_paper']:.3f}) only by "
           f"η = {best['eta']:.2f}, which takes {best['iterations']} iterations, not five: no "
           "single η reproduces both the iteration count and the end point."
           if best["distance_to_paper"] < 0.02 else
           "No η of the scan reproduces the end point closely.")
    )  # fmt: skip
    rows.append(Claim("Part 1: x changes from 2.0 to", "1.51", f"{ex:.3f}",
                      abs(ex - 1.51) < 0.01, expl_xy))  # fmt: skip
    rows.append(Claim("Part 1: y changes from 2.0 to", "2.85", f"{ey:.3f}",
                      abs(ey - 2.85) < 0.01, "See the row above (same scan)."))  # fmt: skip
    return rows


def _position_claims(example: ExampleRun, eta_analysis: dict) -> list[Claim]:
    """Part 2 of Section III-C: the iteration count, the contact angles and ψ at iteration ends,
    and the decreasing changes."""
    h, p = example.heading, example.position
    assert h is not None and p is not None
    rows: list[Claim] = []
    d0 = p.errors[0]
    nb = contraction_iterations(PAPER_ETA, d0, PAPER_TOL)
    from_paper = eta_analysis.get("position_from_paper_point")
    rows.append(Claim(
        "Part 2: \"after ten iterations\" the position error < 0.001 (η = 0.6)",
        str(PAPER_POSITION_ITERATIONS), f"{p.iterations} (error {_fmt(p.errors[-1])})",
        p.iterations == PAPER_POSITION_ITERATIONS,
        f"Our part 2 starts at distance {d0:.3f} (not the paper's "
        f"{math.hypot(*PAPER_PART1_END_XY):.3f}); the (1 − η) contraction alone needs ≥ {nb} "
        f"iterations from there; the measured first ratios "
        f"{', '.join(f'{r:.2f}' for r in p.contraction[:4])} are slower than 0.4 (the nilpotent "
        "approximation is poor far from the goal), the last ones ≈ "
        f"{p.contraction[-1]:.2f}."
        + (f" Started from the paper's part-1 end (0, 0, 0, 1.51, 2.85) instead, part 2 takes "
           f"{from_paper['iterations']} iterations ({from_paper['status']})."
           if from_paper else ""),
    ))  # fmt: skip
    cmax = max(example.max_abs_contact_integer_times, h.max_abs_contact_at_ends,
               p.max_abs_contact_at_ends)  # fmt: skip
    rows.append(Claim(
        "ϑ, ϕ are zero at the end of each iteration (integer times), both parts",
        "0", f"max |ϑ|, |ϕ| = {cmax:.1e}", cmax < 1e-9,
        "Measured on the integrated circle paths before the loop re-closes them, and on "
        "plan.sample at integer times.",
    ))  # fmt: skip
    rows.append(Claim(
        "ψ keeps zero values at the end of each iteration (integer times) in part 2",
        "0", f"max |ψ| at iteration ends = {example.max_abs_psi_iteration_ends_part2:.1e} "
        f"(drift within part 2 {p.max_abs_psi_drift_at_ends:.1e})",
        p.max_abs_psi_drift_at_ends < 1e-9
        and example.max_abs_psi_iteration_ends_part2 < PAPER_TOL,
        "ψ at iteration ends is the part-1 residual (below the 0.001 tolerance); the figure "
        "eight leaves it unchanged to rounding. Time convention: the library's figure eight is "
        "two circles of ΔT each (2ΔT per iteration), so at the odd integer times (middle of a "
        f"figure eight) |ψ| reaches {example.max_abs_psi_integer_times_part2:.2f}; the paper's "
        "'integer moments' suggest one iteration per ΔT (circles of ΔT/2), which only rescales "
        "time: the paths do not depend on ΔT (r ∝ ω).",
    ))  # fmt: skip
    rows.append(Claim(
        "The magnitude of the change of the state decreases as the robot approaches the target",
        "decreasing",
        f"part 1 {'decreasing' if h.change_decreasing else 'not monotone'}, part 2 "
        f"{'decreasing' if p.change_decreasing else 'not monotone'} (‖Δx‖ per iteration: "
        f"{h.change_norms[0]:.3f}→{h.change_norms[-1]:.1e}; {p.change_norms[0]:.3f}→"
        f"{p.change_norms[-1]:.1e})",
        h.change_decreasing and p.change_decreasing,
        "" if h.change_decreasing and p.change_decreasing else
        "Per-iteration norms are listed in data.json (examples.*.heading/position.change_norms).",
    ))  # fmt: skip
    return rows


def _k10_claims(k10_05: ExampleRun, k10_06: ExampleRun, scaling: dict) -> list[Claim]:
    """k = 10 with η = 0.5 and 0.6, and how the input magnitude scales with η."""
    rows: list[Claim] = []
    q5, q6 = k10_05.position, k10_06.position
    it5 = f"{q5.iterations} ({q5.status})" if q5 else k10_05.status
    it6 = f"{q6.iterations} ({q6.status})" if q6 else k10_06.status
    rows.append(Claim(
        "k = 10: η = 0.5 converges", "converges", f"{k10_05.status}, part 2 {it5} iterations",
        k10_05.converged, "",
    ))  # fmt: skip
    rows.append(Claim(
        "k = 10: η = 0.6 does not converge (η must be decreased from 0.6 to 0.5)",
        "does not converge", f"{k10_06.status}, part 2 {it6} iterations",
        not k10_06.converged,
        "" if not k10_06.converged else
        "With the stated algorithm (constant η, tolerance 0.001) η = 0.6 converges for k = 10 "
        "in our runs; see also the Fig. 8 sweep for k = 10 in sweep.csv. The paper's statement "
        "may refer to its iteration cap or to a different convergence test, which it does not give.",
    ))  # fmt: skip
    if q5 and q6:
        rows.append(Claim(
            "k = 10: decreasing η (0.6 → 0.5) increases the number of iterations",
            "more iterations at 0.5", f"{q5.iterations} at η = 0.5 vs {q6.iterations} at 0.6",
            q5.iterations > q6.iterations,
            "" if q5.iterations > q6.iterations else
            "At k = 10 the approximation is poor far from the goal: with η = 0.6 the early "
            f"iterations barely reduce the distance (ratios "
            f"{', '.join(f'{r:.2f}' for r in q6.contraction[:4])}), with η = 0.5 faster "
            f"({', '.join(f'{r:.2f}' for r in q5.contraction[:4])}).",
        ))  # fmt: skip
    rows.append(Claim(
        "The input magnitude is directly proportional to η",
        f"r(0.5)/r(0.6) = {scaling['eta_ratio']:.3f}",
        f"part 1 {scaling['heading_r_ratio']:.3f}, part 2 {scaling['position_r_ratio']:.3f}",
        abs(scaling["heading_r_ratio"] - scaling["eta_ratio"]) < 1e-6,
        f"By (32)-(38) r ∝ √η (√(5/6) = {scaling['sqrt_eta_ratio']:.3f}) and by (41)-(55) "
        f"r ∝ ∛η (∛(5/6) = {scaling['cbrt_eta_ratio']:.3f}); smaller η still gives smaller "
        "circles, as the paper says, but not proportionally.",
    ))  # fmt: skip

    return rows


def _fig8_claims(sweep: Sequence[SweepPoint], sweep_fixed: Sequence[SweepPoint]) -> list[Claim]:
    """Fig. 8: the convergence interval of η against k."""
    rows: list[Claim] = []

    def edges(points: Sequence[SweepPoint]) -> tuple[list[float], dict[float, dict]]:
        iv = convergence_intervals(points)
        ks = sorted(iv)
        return [
            (iv[k]["longest_interval"] or [0.0, 0.0])[1] for k in ks
        ], iv  # upper ends of the longest converged η-interval, in k order

    def edges_txt(points: Sequence[SweepPoint]) -> str:
        iv = convergence_intervals(points)
        return ", ".join(
            f"k = {k:g}: {iv[k]['n_converged']}/{iv[k]['n_total']}"
            + (f" [{iv[k]['longest_interval'][0]:.2f}, {iv[k]['longest_interval'][1]:.2f}]"
               if iv[k]["longest_interval"] else "")
            for k in sorted(iv)
        )  # fmt: skip

    up_fixed, _ = edges(sweep_fixed)
    up_shared, _ = edges(sweep)
    shrink_fixed = all(b <= a for a, b in itertools.pairwise(up_fixed))
    shrink_shared = all(b <= a for a, b in itertools.pairwise(up_shared))
    strict_fixed = all(b < a for a, b in itertools.pairwise(up_fixed))
    rows.append(Claim(
        "Fig. 8: the η-interval of convergence shrinks as k grows",
        "shrinking",
        f"part 1 at η = 0.6: {edges_txt(sweep_fixed)}; same η in both parts: "
        f"{edges_txt(sweep)}",
        shrink_fixed,
        ("Upper end of the converged η-interval (cap 100) is non-increasing in k"
         + (" (strictly)" if strict_fixed else " (ties at the 0.04 grid)")
         + " when the second part starts from the same point for every η. ")
        + ("With the same η in both parts the same holds. " if shrink_shared else
           "With the same η in both parts k = 0 loses the high η because its first part "
           "stops (status 'singular': the heading circle of radius √(η|Δψ|/π) reaches the "
           "singular line for |2k − 1| = 1), not because the second part fails. ")
        + "The lower end is set by the iteration cap (η = 0.04 needs ≈ 190 iterations), "
        "not by divergence.",
    ))  # fmt: skip
    return rows


def _k10_edge_evidence(sweep: Sequence[SweepPoint]) -> str:
    """Where η = 0.6 sits in the k = 10 sweep (evidence for the k = 10, η = 0.6 row)."""
    k10 = {s.eta: s for s in sweep if s.k == 10.0}
    k10_txt = ""
    if k10:
        conv10 = sorted(e for e, s in k10.items() if s.converged)
        nxt = [e for e in sorted(k10) if conv10 and e > conv10[-1]]
        k10_txt = (
            (
                f" In the sweep (k = 10, same η in both parts) the largest converging η is "
                f"{conv10[-1]:.2f}"
                + (f" and η = {nxt[0]:.2f} is {k10[nxt[0]].status}" if nxt else "")
                + ": η = 0.6 sits at the edge of the convergence interval, so the paper's "
                "'0.6 fails' is consistent with an edge slightly lower than ours."
            )
            if conv10
            else ""
        )
    return k10_txt


def _bound_claims(
    h: PartMetrics, p: PartMetrics, sweep: Sequence[SweepPoint], sweep_fixed: Sequence[SweepPoint]
) -> list[Claim]:
    """The hemisphere bounds (39)-(40), (57): hold in the example, guard the singularity only."""
    rows: list[Claim] = []
    allpts = list(sweep) + list(sweep_fixed)
    viol = [s for s in allpts if not s.bounds_ok]
    sing_ok = [s for s in allpts if s.bounds_ok and "singular" in (s.status, s.part1_status)]
    rows.append(Claim(
        "Hemisphere bounds (39)-(40), (57) hold in the example",
        "hold", f"part 1 {'hold' if h.bounds_ok else 'violated'}, part 2 "
        f"{'hold' if p.bounds_ok else 'violated'}; max |ϑ|, |ϕ| on the path "
        f"{max(h.max_excursion, p.max_excursion):.3f} < π/2",
        h.bounds_ok and p.bounds_ok, "",
    ))  # fmt: skip
    rows.append(Claim(
        "Which η of the sweep violate the bounds (39), (57) (the paper: they guard the "
        "singularity, not convergence)", "not stated",
        f"{len(viol)} of {len(allpts)} sweep points violate them"
        + (": " + ", ".join(f"(k={s.k:g}, η={s.eta:.2f})" for s in viol[:8]) if viol else ""),
        True,
        "Non-converged points that satisfy the bounds show that the bounds are unrelated to "
        f"convergence: {sum((not s.converged) and s.bounds_ok for s in allpts)} such points.",
    ))  # fmt: skip
    rows.append(Claim(
        "If η satisfies (39) / (57) the contact point stays in the lower hemisphere",
        "guaranteed",
        f"{len(sing_ok)} sweep points satisfy the bounds but a circle reaches |ϕ| ≥ π/2"
        + (": " + ", ".join(sorted({f"(k={s.k:g}, η={s.eta:.2f})" for s in sing_ok})) if sing_ok
           else ""),
        not sing_ok,
        "" if not sing_ok else
        "The text bounds |ϑ|, |ϕ| by r/ω, but the circle (33)-(34) passes through the start "
        "point, so |ϕ| reaches 2r/ω (the library's singular check uses the true excursion "
        "ρ(1 + |cos θ|)). With r/ω = √(η|Δψ|/(|2k − 1|π)), k = 0, |Δψ| = 3π/4: 2r/ω ≥ π/2 for "
        f"η ≥ {math.pi**3 / (16 * 0.75 * math.pi):.3f}.",
    ))  # fmt: skip
    return rows


def _gamma_claims(gamma: list[dict]) -> list[Claim]:
    """Γ of (18) tends to singular as k grows."""
    rows: list[Claim] = []
    g = {row["k"]: row for row in gamma}
    rows.append(Claim(
        "As k → ∞ the matrix Γ of (18) becomes singular",
        "singular", ", ".join(f"k = {k:g}: det Γ = {g[k]['det']:.2e}" for k in sorted(g)),
        abs(g[max(g)]["det"]) < abs(g[min(g)]["det"]),
        "",
    ))  # fmt: skip
    return rows


def build_claims(
    example: ExampleRun,
    k10_05: ExampleRun,
    k10_06: ExampleRun,
    eta_analysis: dict,
    sweep: Sequence[SweepPoint],
    sweep_fixed: Sequence[SweepPoint],
    scaling: dict,
    gamma: list[dict],
) -> list[Claim]:
    """Every number and claim of Section III-C against our result, with evidence where they differ.

    ``sweep`` is the Fig. 8 sweep with the same η in both parts, ``sweep_fixed`` the one with the
    first part at η = 0.6 (the second part then starts from the same point for every η).
    """
    h, p = example.heading, example.position
    assert h is not None and p is not None, "the paper example must run both parts"
    rows = [
        *_heading_claims(h, eta_analysis),
        *_position_claims(example, eta_analysis),
        *_k10_claims(k10_05, k10_06, scaling),
        *_fig8_claims(sweep, sweep_fixed),
    ]
    # The k = 10, η = 0.6 row gets the sweep's evidence appended.
    evidence = _k10_edge_evidence(sweep)
    for i, row in enumerate(rows):
        if row.claim.startswith("k = 10: η = 0.6 does not converge") and not row.agree:
            rows[i] = Claim(row.claim, row.paper, row.ours, row.agree, row.explanation + evidence)
    return [*rows, *_bound_claims(h, p, sweep, sweep_fixed), *_gamma_claims(gamma)]


def claims_markdown(rows: Sequence[Claim]) -> str:
    """The claims table as Markdown."""

    def esc(s: str) -> str:
        return s.replace("|", "\\|").replace("\n", " ")

    cells = [(esc(r.claim), esc(r.paper), esc(r.ours), "yes" if r.agree else "no",
              esc(r.explanation)) for r in rows]  # fmt: skip
    header = ("claim", "paper", "ours", "agree", "explanation / evidence")
    return "\n".join(table(header, cells))
