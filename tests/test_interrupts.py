"""SIGINT and SIGTERM while an IPOPT solve is in progress stop the command (issue 36).

Each command runs as a real process with ``tests/probe_site`` on its ``PYTHONPATH``: its
``sitecustomize`` wraps CasADi's ``nlpsol`` so that chosen solves cannot converge and announce
their first iteration with a file (its name holds the solving process's pid). The signal is sent
once that file exists, so it lands inside IPOPT's loop, in this process, in a forked guess or in
a Dask worker. What must hold: exit 130, "interrupted" on stderr, no traceback, no result that
looks complete, and no process of the run left 1 s after it ended (every process the command
started carries a token in its environment, looked for in ``/proc``).
"""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

import sphere_rotors
from sphere_rotors.interrupts import STOP_GRACE, solve_interruptibly
from tests.support import subprocess_env

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

ROOT = Path(sphere_rotors.__file__).resolve().parents[1]
PROBE_SITE = Path(__file__).resolve().parent / "probe_site"
SMALL_NLP = PROBE_SITE / "small_nlp.py"
#: A 3 m motion at the default model: the minimum-time method runs IPOPT.
SCENARIO = 'name = "probe"\nstart = [0, 0, 0.5, 3, 1]\ngoal = [0, 0, 0, 0, 0]\n'
TOKEN_VARIABLE = "SPHERE_ROTORS_INTERRUPT_TEST_TOKEN"


def _processes_with(token: str) -> list[int]:
    """The live processes whose environment holds ``token``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            env = (entry / "environ").read_bytes()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if f"{TOKEN_VARIABLE}={token}".encode() in env and state != "Z":
            found.append(int(entry.name))
    return found


def _command_line(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:120]
    except OSError:
        return ""


def _is_tracker(pid: int) -> bool:
    return "multiprocessing.resource_tracker" in _command_line(pid)


def interrupted_run(tmp_path: Path, args: list[str], *, sig: int = signal.SIGINT,
                    to: str = "command", parent: str = "long", child: str = "plain",
                    workers: str = "1", hold: str = "", marker: str = "solving",
                    markers: int = 1) -> tuple[subprocess.CompletedProcess, Path]:  # fmt: skip
    """Run ``sphere-rotors ARGS`` (cwd ``tmp_path``), send ``sig`` once a probed solve is in its
    loop, and wait for the end. ``to``: ``"command"`` (its pid), ``"solver"`` (the process whose
    solve announced itself: a forked guess, a Dask worker) or ``"group"`` (as Ctrl-C in a
    terminal does); with ``markers`` = 2, once two processes announce a solve (the parent's and a
    forked guess's), the signal goes to the first announced. Checks that no process of the run is
    left 1 s after it ended; returns the completed process and the announcing file."""
    # Within 1 s of the signal, every process the command started is gone (a Dask worker busy in
    # a solve used to be waited for 4 s by its nanny), and 1 s after the command ended, all.
    probe = tmp_path / "probe"
    probe.mkdir()
    token = uuid.uuid4().hex
    env = {**subprocess_env(), "PYTHONPATH": os.pathsep.join([str(ROOT), str(PROBE_SITE)]),
           "PROBE_DIR": str(probe), "PROBE_PARENT": parent, "PROBE_CHILD": child,
           "SPHERE_ROTORS_PLAN_WORKERS": workers, TOKEN_VARIABLE: token, "PROBE_HOLD": hold}  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "sphere_rotors", *args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 180
        found = None
        while found is None and time.monotonic() < deadline and proc.poll() is None:
            announced = sorted(probe.glob(f"{marker}-*"), key=lambda p: p.stat().st_mtime)
            found = announced[0] if len(announced) >= markers else None
            time.sleep(0.02)
        assert found is not None, proc.communicate(timeout=60)
        solver_pid = int(found.name.split("-")[1])
        assert proc.poll() is None
        sent = time.monotonic()
        if to == "group":
            os.killpg(proc.pid, sig)
        else:
            os.kill(solver_pid if to == "solver" else proc.pid, sig)
        # The processes the command started (but multiprocessing's resource tracker, which
        # exits with its parent), watched until 1 s after the command ended.
        last_child, seen = sent, {}
        ended: float | None = None
        while ended is None or time.monotonic() < ended + 1.0:
            if ended is None and proc.poll() is not None:
                ended = time.monotonic()
            alive = [p for p in _processes_with(token) if p != proc.pid and not _is_tracker(p)]
            if alive:
                last_child = time.monotonic()
                seen.update((p, _command_line(p)) for p in alive if p not in seen)
            assert time.monotonic() < sent + 60, "the command did not end"
            time.sleep(0.02)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    left = _processes_with(token)
    for pid in left:  # not to leak them into the other tests
        os.kill(pid, signal.SIGKILL)
    assert not left, f"processes of the run left 1 s after it ended: {left}"
    assert last_child - sent <= 1.0, (
        f"its processes lived {last_child - sent:.2f} s after the signal: {seen}"
    )
    return subprocess.CompletedProcess(args, proc.returncode, out.decode(), err.decode()), found


def assert_interrupted(res: subprocess.CompletedProcess) -> None:
    assert res.returncode == 130, (res.returncode, res.stdout[-2000:], res.stderr[-3000:])
    assert "interrupted" in res.stderr.splitlines()
    assert "Traceback" not in res.stderr, res.stderr


def _scenario(tmp_path: Path) -> str:
    path = tmp_path / "probe.toml"
    path.write_text(SCENARIO)
    return str(path)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_plan_stops_inside_the_solve(tmp_path, sig):
    """Before the fix, CasADi swallowed the KeyboardInterrupt: the first guess counted as failed,
    the second was solved, and ``plan`` printed a complete plan with exit 0."""
    res, _ = interrupted_run(tmp_path, ["plan", "--start", "0,0,0.5,3,1", "--goal", "0,0,0,0,0"],
                             sig=sig, parent="long,plain")  # fmt: skip
    assert_interrupted(res)
    assert res.stdout == ""  # no plan printed


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_play_stops_inside_the_solve_and_writes_no_run(tmp_path, sig):
    scenario = _scenario(tmp_path)
    res, _ = interrupted_run(tmp_path, ["play", scenario, "--out", "run", "--no-video",
                                        "--no-progress"], sig=sig, parent="long,plain")  # fmt: skip
    assert_interrupted(res)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["probe", "probe.toml"]  # no staging


@pytest.mark.slow
@pytest.mark.parametrize(("command", "to"), [("plan", "solver"), ("plan", "command"),
                                             ("plan", "group"), ("play", "group")])  # fmt: skip
def test_a_forked_guess_interrupted_stops_the_plan(tmp_path, command, to):
    """The first guess fails at once; the second, solved in a forked process, is in its loop
    when the signal reaches it (alone, or the parent alone, or both as Ctrl-C does)."""
    args = (["plan", "--start", "0,0,0.5,3,1", "--goal", "0,0,0,0,0"] if command == "plan"
            else ["play", _scenario(tmp_path), "--out", "run", "--no-video", "--no-progress"])  # fmt: skip
    res, marker = interrupted_run(tmp_path, args, parent="fail", child="long", workers="2",
                                  to=to)  # fmt: skip
    assert_interrupted(res)
    assert res.stdout == "" if command == "plan" else "verdict" not in res.stdout
    assert not os.path.exists(f"/proc/{marker.name.split('-')[1]}")  # the guess was reaped
    assert not (tmp_path / "run").exists()
    assert not list(tmp_path.glob(".run.*"))  # no staging folder


@pytest.mark.slow
@pytest.mark.parametrize(("jobs", "sig"), [("1", signal.SIGTERM), ("1", signal.SIGINT),
                                           ("2", signal.SIGTERM)],
                         ids=["1-SIGTERM", "1-SIGINT", "2-SIGTERM"])  # fmt: skip
def test_validate_stops_inside_the_solve_and_writes_no_report(tmp_path, jobs, sig):
    scenario = _scenario(tmp_path)
    res, _ = interrupted_run(tmp_path, ["validate", scenario, scenario, "--jobs", jobs, "--out",
                                        "val", "--no-progress"], sig=sig,
                             parent="long,plain")  # fmt: skip
    assert_interrupted(res)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["probe", "probe.toml"]


CAMPAIGN = """
name = "probe"
seed = 3
cases = 2

[goal]
distance = { uniform = [2.0, 3.0] }
bearing = { uniform = ["-pi", "pi"] }
"""


@pytest.mark.slow
@pytest.mark.parametrize(("to", "sig"), [("group", signal.SIGINT), ("command", signal.SIGTERM)],
                         ids=["SIGINT-group", "SIGTERM-command"])  # fmt: skip
def test_a_campaign_stops_inside_a_worker_s_solve_and_records_no_row(tmp_path, to, sig):
    spec = tmp_path / "probe.toml"
    spec.write_text(CAMPAIGN)
    res, _ = interrupted_run(tmp_path, ["campaign", str(spec), "--out", "camp", "--workers", "1",
                                        "--batch", "1", "--no-progress", "--no-dashboard"],
                             to=to, sig=sig, parent="long,plain")  # fmt: skip
    assert_interrupted(res)
    camp = tmp_path / "camp"
    assert not (camp / "results.parquet").exists() and not (camp / "report").exists()
    assert not list(camp.glob("results/*.parquet"))  # no row: the case in progress is not done


@pytest.mark.slow
@pytest.mark.parametrize("command", ["plan", "play"])
def test_a_solver_that_solves_on_after_the_signal_is_ended_with_its_forked_guess(tmp_path,
                                                                               command):  # fmt: skip
    """A solver that takes the interrupt for a failed evaluation and solves on (FATROP does; the
    probe's *deaf* solver for two minutes), while a forked guess is in IPOPT's loop: the
    watchdog ends the command 0.5 s after SIGTERM, its guess killed, its staging folder gone."""
    args = (["plan", "--start", "0,0,0.5,3,1", "--goal", "0,0,0,0,0"] if command == "plan"
            else ["play", _scenario(tmp_path), "--out", "run", "--no-video", "--no-progress"])  # fmt: skip
    started = time.monotonic()
    res, marker = interrupted_run(tmp_path, args, sig=signal.SIGTERM, parent="deaf",
                                  child="long", workers="2", markers=2)  # fmt: skip
    assert_interrupted(res)
    assert res.stdout == "" if command == "plan" else "verdict" not in res.stdout
    assert len(list(marker.parent.glob("solving-*"))) == 2  # the command's and its guess's
    assert time.monotonic() - started < 60  # the deaf solve lasts 120 s
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["probe", *(["probe.toml"] if command == "play" else [])]
    )  # no run, no staging folder


#: (command, a module it imports while it starts): the package's imports (SciPy, before main
#: runs) and each command's heavy one.
START_UP = {"plan-package-import": ("plan", "scipy.spatial"), "plan-mujoco-import": ("plan", "mujoco"),
            "play-mujoco-import": ("play", "mujoco"), "validate-mujoco-import": ("validate", "mujoco"),
            "campaign-dask-import": ("campaign", "distributed")}  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize(("command", "module"), START_UP.values(), ids=START_UP.keys())
def test_a_signal_during_start_up_imports_exits_130(tmp_path, sig, command, module):
    """While the package is imported (SciPy: before main runs) or MuJoCo is (the command's
    first work): SIGINT gave a KeyboardInterrupt traceback and rc -2, SIGTERM a silent -15 or an
    ImportError traceback when a clean-up imported the module cut short again."""
    spec = tmp_path / "spec.toml"
    spec.write_text(CAMPAIGN)
    args = {"plan": ["plan", "--start", "0,0,0.5,3,1", "--goal", "0,0,0,0,0"],
            "play": ["play", _scenario(tmp_path), "--out", "run", "--no-video"],
            "validate": ["validate", _scenario(tmp_path), "--jobs", "1", "--out", "run"],
            "campaign": ["campaign", str(spec), "--out", "run", "--workers", "1"]}[command]  # fmt: skip
    res, _ = interrupted_run(tmp_path, args, sig=sig, hold=module, marker="importing")
    assert_interrupted(res)
    assert res.stdout == ""
    assert not (tmp_path / "run").exists() or command == "campaign"
    assert not list(tmp_path.glob("run/results/*.parquet"))  # a campaign: no row


def test_solve_interruptibly_raises_what_the_handler_raised_during_the_call():
    """The mechanism without a process: a handler that raises inside a call that swallows every
    exception (as CasADi does) still stops the caller; one that does not raise changes nothing."""

    def swallowing() -> str:
        try:
            signal.raise_signal(signal.SIGINT)
        except BaseException:  # what CasADi's interface does with the handler's exception
            return "returned as if failed"
        return "no signal"

    # Python's own handler, whatever an earlier test in this process left (an in-process
    # ``main()`` without argv leaves the program's note-only handler, as the CLI must).
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            solve_interruptibly(swallowing)
    finally:
        signal.signal(signal.SIGINT, before)
    old = signal.signal(signal.SIGINT, lambda s, f: None)
    try:
        assert solve_interruptibly(swallowing) == "no signal"
    finally:
        signal.signal(signal.SIGINT, old)
    assert signal.getsignal(signal.SIGINT) is old


#: CasADi's solvers as the project uses them (IPOPT) or will (FATROP, sqpmethod: replanning).
SOLVERS = [("ipopt", signal.SIGINT), ("sqpmethod", signal.SIGINT), ("fatrop", signal.SIGINT),
           ("fatrop", signal.SIGTERM)]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(
    ("plugin", "sig"), SOLVERS, ids=["ipopt", "sqpmethod", "fatrop", "fatrop-SIGTERM"]
)
def test_every_casadi_solver_is_stopped_mid_solve(plugin, sig):
    """The wrapper makes no assumption on the solver: IPOPT returns a status, sqpmethod raises
    its own RuntimeError, and FATROP takes the interrupt for a failed evaluation and solved on
    to its own end (about 2 s more) before the watchdog ended the process."""
    env = {**subprocess_env(), "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, str(SMALL_NLP), plugin], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline() == b"solving\n"
        time.sleep(0.2)  # inside the solver's loop (IPOPT, sqpmethod: minutes; FATROP: 2 s)
        assert proc.poll() is None
        sent = time.monotonic()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    res = subprocess.CompletedProcess([plugin], proc.returncode, out.decode(), err.decode())
    assert_interrupted(res)
    assert "returned" not in res.stdout
    assert took < STOP_GRACE + 0.7, f"{plugin} went on {took:.2f} s after the signal"


#: CasADi's factories of solvers (each built solver is a Function that catches exceptions).
SOLVER_FACTORIES = {"nlpsol", "qpsol", "conic", "rootfinder", "integrator"}


def _direct_solver_calls(path: Path) -> list[str]:
    """The calls in ``path`` of a CasADi solver factory or solver not made through
    ``solve_interruptibly``. A solver is a name bound to a factory's result, or one whose
    ``.stats()`` is read (CasADi's solvers have them)."""
    tree = ast.parse(path.read_text())
    solvers: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            if node.func.attr == "stats" and not node.args:
                solvers.add(ast.unparse(node.func.value))
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call):
            made = [ast.unparse(node.value.func), *map(ast.unparse, node.value.args[:1])]
            if any(m.split(".")[-1] in SOLVER_FACTORIES for m in made):
                solvers.update(ast.unparse(t) for t in node.targets)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            name = ast.unparse(node.func)
            direct_factory = name.startswith(("ca.", "casadi.")) and (
                name.split(".")[-1] in SOLVER_FACTORIES
            )
            if direct_factory or name in solvers:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {name}(...)")
    return found


def test_every_casadi_solver_call_goes_through_the_wrapper():
    """The package and its scripts build and call their CasADi solvers through
    ``solve_interruptibly`` (at c85190e, transcription.py called ``ca.nlpsol`` and its solver
    directly)."""
    files = sorted([*(ROOT / "sphere_rotors").rglob("*.py"), *(ROOT / "scripts").rglob("*.py")])
    using = [f for f in files if "casadi" in f.read_text()]
    assert any(f.name == "transcription.py" for f in using)  # the search finds the planner's
    assert [c for f in using for c in _direct_solver_calls(f)] == []
