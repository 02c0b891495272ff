"""A small NLP solved for seconds by a chosen CasADi plugin, under the command line's signal
handling: ``python small_nlp.py PLUGIN`` (test_interrupts sends a signal mid-solve).

The problem is a chain of ``STAGES`` stages (x₊ = (x₁ + 0.1 x₂, x₂ + 0.1 sin u)) whose end must
reach (100, 0), with tolerances no solver meets: IPOPT and sqpmethod iterate until stopped,
FATROP for about 2 s (1741 iterations) before it gives up. ``solving`` on stdout says that the
solver is built and its call starts; ``returned STATUS`` that it ended by itself. The exit code
and message of an interrupt are the command line's (130, "interrupted").
"""

from __future__ import annotations

import sys

import casadi as ca

from sphere_rotors.interrupts import EXIT_INTERRUPTED, solve_interruptibly, stopping_on_signals

STAGES = 300


def problem() -> tuple[dict, int]:
    """The NLP (``x``, ``f``, ``g``) and the number of its equality constraints."""
    xs = [ca.SX.sym(f"x{k}", 2) for k in range(STAGES + 1)]
    us = [ca.SX.sym(f"u{k}", 1) for k in range(STAGES)]
    w, g, f = [], [], 0
    for k in range(STAGES):
        w += [xs[k], us[k]]
        g.append(xs[k + 1] - ca.vertcat(xs[k][0] + 0.1 * xs[k][1], xs[k][1] + 0.1 * ca.sin(us[k])))
        f += us[k] ** 2 + ca.sin(xs[k][0]) ** 2
    w.append(xs[STAGES])
    g.append(xs[STAGES] - ca.DM([100.0, 0.0]))
    gv = ca.vertcat(*g)
    return {"x": ca.vertcat(*w), "f": f, "g": gv}, gv.numel()


def options(plugin: str, n_g: int) -> dict:
    """Options that keep ``plugin`` iterating and quiet."""
    if plugin == "ipopt":
        return {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": 10**6, "ipopt.tol": 1e-30, "ipopt.acceptable_iter": 0,
                "ipopt.acceptable_tol": 1e-30, "ipopt.constr_viol_tol": 1e-30}  # fmt: skip
    if plugin == "fatrop":
        return {"print_time": False, "structure_detection": "auto", "equality": [True] * n_g,
                "fatrop.print_level": 0, "fatrop.max_iter": 10**6, "fatrop.tol": 1e-30}  # fmt: skip
    if plugin == "sqpmethod":
        return {"print_time": False, "print_header": False, "print_iteration": False,
                "print_status": False, "max_iter": 10**6, "tol_du": 1e-30, "tol_pr": 1e-30,
                "error_on_fail": False, "qpsol": "qrqp",
                "qpsol_options": {"print_iter": False, "print_header": False,
                                  "error_on_fail": False}}  # fmt: skip
    raise SystemExit(f"unknown plugin {plugin!r}")


def main(plugin: str) -> int:
    with stopping_on_signals(program=True):
        try:
            nlp, n_g = problem()
            solver = solve_interruptibly(ca.nlpsol, "small", plugin, nlp, options(plugin, n_g))
            print("solving", flush=True)
            solve_interruptibly(solver, x0=0, lbg=0, ubg=0)
            print(f"returned {solver.stats().get('return_status')}", flush=True)
            return 0
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr, flush=True)
            return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
