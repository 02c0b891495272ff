"""IPOPT solves that announce themselves, so that a test can send a signal while one is in
progress (test_interrupts): with this folder on ``PYTHONPATH`` and ``PROBE_DIR`` set, every
Python process (``python -m sphere_rotors``, its Dask workers) loads this at start-up.

CasADi's ``nlpsol`` is wrapped before the package builds its solver (it looks ``ca.nlpsol`` up
when it builds, so any version of the package is probed alike). A solver's call is one of:

- *long*: IPOPT with no way to converge (``tol`` 1e-30, no acceptable level, a huge iteration
  cap), running for minutes unless stopped; its iteration callback writes the file
  ``$PROBE_DIR/solving-PID`` at its first iteration (so the signal lands in the C++ loop);
- *fail*: one iteration (a failed guess, at once);
- *deaf*: a solver that takes a signal's exception for a failed evaluation and solves on (as
  FATROP does), for two minutes, in Python: it writes ``$PROBE_DIR/solving-PID`` first;
- *plain*: the package's own solver.

``PROBE_PARENT`` lists the kinds of this process's solves in order (the last repeats;
default ``plain``), ``PROBE_CHILD`` the kind of every solve in a forked guess (default
``plain``).

``PROBE_HOLD=MODULE``: the first import of MODULE writes ``$PROBE_DIR/importing-PID`` and then
waits (a minute, in Python), so that a signal lands inside that import.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path

if os.environ.get("PROBE_DIR"):
    import casadi as ca
else:  # an ordinary interpreter
    ca = None

_MAIN_PID = os.getpid()
_real_nlpsol = ca.nlpsol if ca is not None else None


class _Announce(ca.Callback if ca is not None else object):  # type: ignore[misc]
    """IPOPT's iteration callback: writes the marker once, lets IPOPT go on."""

    def __init__(self, nx: int, ng: int, np_: int) -> None:
        ca.Callback.__init__(self)
        self.sizes = {"x": nx, "f": 1, "g": ng, "lam_x": nx, "lam_g": ng, "lam_p": np_}
        self.written = False
        self.construct("announce", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.sizes[ca.nlpsol_out(i)], 1)

    def eval(self, arg: list) -> list:
        if not self.written:
            self.written = True
            path = Path(os.environ["PROBE_DIR"]) / f"solving-{os.getpid()}"
            path.write_text("solving")
        return [0]


class _Probed:
    """The package's solver, or a long or failing variant, chosen per call."""

    def __init__(self, name: str, plugin: str, nlp: dict, opts: dict) -> None:
        self.plain = _real_nlpsol(name, plugin, nlp, opts)
        sizes = (nlp["x"].numel(), nlp["g"].numel(), nlp["p"].numel())
        self.callback = _Announce(*sizes)
        long = {**opts, "ipopt.tol": 1e-30, "ipopt.acceptable_iter": 0,
                "ipopt.acceptable_tol": 1e-30, "ipopt.max_iter": 10**6,
                "ipopt.constr_viol_tol": 1e-30, "iteration_callback": self.callback}  # fmt: skip
        self.long = _real_nlpsol(name + "_long", plugin, nlp, long)
        self.fail = _real_nlpsol(name + "_fail", plugin, nlp, {**opts, "ipopt.max_iter": 1})
        self.calls = 0
        self.last = self.plain

    def _kind(self) -> str:
        if os.getpid() != _MAIN_PID:
            return os.environ.get("PROBE_CHILD", "plain")
        kinds = os.environ.get("PROBE_PARENT", "plain").split(",")
        self.calls += 1
        return kinds[min(self.calls, len(kinds)) - 1]

    def __call__(self, **args):
        kind = self._kind()
        if kind == "deaf":
            self.last = self.fail
            (Path(os.environ["PROBE_DIR"]) / f"solving-{os.getpid()}").write_text("solving")
            end = time.monotonic() + 120
            while time.monotonic() < end:
                with contextlib.suppress(KeyboardInterrupt):  # a failed evaluation: solve on
                    time.sleep(0.01)
            return self.fail(**args)
        self.last = getattr(self, kind)
        if kind == "long":
            self.callback.written = False
        return self.last(**args)

    def stats(self) -> dict:
        return self.last.stats()


def _nlpsol(name: str, plugin: str, nlp: dict, opts: dict | None = None) -> _Probed:
    return _Probed(name, plugin, nlp, dict(opts or {}))


class _Hold:
    """A finder that finds nothing: it holds the import of ``PROBE_HOLD`` once."""

    def __init__(self, name: str) -> None:
        self.name = name

    def find_spec(self, name: str, path: object = None, target: object = None) -> None:
        if name == self.name:
            self.name = ""
            (Path(os.environ["PROBE_DIR"]) / f"importing-{os.getpid()}").write_text(name)
            time.sleep(60)


if ca is not None:
    ca.nlpsol = _nlpsol
    if os.environ.get("PROBE_HOLD"):
        sys.meta_path.insert(0, _Hold(os.environ["PROBE_HOLD"]))
