"""Reliability, second round (issue 19): one test per defect, named after its item, each running
the command of the issue (the CLI in a subprocess where the item is a command): campaigns that
never lose rows, locks that cannot be abused, servers that fail fast, and the smaller defects."""

from __future__ import annotations

import contextlib
import http.server
import math
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sphere_rotors.batch.rows import COLUMNS, arrow_schema, lost_row
from sphere_rotors.batch.spec import parse_spec
from sphere_rotors.batch.store import ResultStore, prepare_folder

from .forked_cli import run_module
from .support import strict_json, subprocess_env
from .test_reliability import QUICK
from .test_reliability import SHORT as AUDIT_SHORT

#: A campaign whose every case is an instant error row (k = 0.5 and 0.7 are no valid k: (0, 1]
#: is excluded), so that the commands below exercise the store and the engine in seconds.
QUICK_SPEC = """name = "quick"
seed = 7
cases = {cases}
[start]
psi = {{ uniform = [-0.2, 0.2] }}
[goal]
distance = {{ uniform = [0.05, 0.15] }}
[robot]
k = {{ choice = [0.5, 0.7] }}
"""
#: A 10-second scenario of the first round's audit (start (0, 0, 0.2, 0.1, 0.1) to 0).
SHORT = AUDIT_SHORT.format(name="short", psi=0.2, x=0.1, y=0.1)
#: The marker of fabricated rows: a re-run must keep these rows, not recompute them.
KEPT = "fabricated-row"


def cli(*args: str, cwd: Path | None = None, timeout: float = 120, env: dict | None = None,
        **kw) -> subprocess.CompletedProcess:  # fmt: skip
    """``python -m sphere_rotors ARGS`` in a child process (forked from a warm interpreter:
    :mod:`tests.forked_cli`); never a traceback on stderr."""
    proc = run_module(args, cwd=cwd, env={**subprocess_env(), **(env or {})}, timeout=timeout,
                      **kw)  # fmt: skip
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert "Traceback" not in proc.stdout, proc.stdout[-3000:]
    return proc


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def quick_spec(tmp: Path, cases: int = 6, name: str = "quick.toml") -> Path:
    return write(tmp / name, QUICK_SPEC.format(cases=cases))


def fabricated_rows(spec, ids) -> list[dict]:
    """Rows of a finished campaign, as the store holds them (their ``worker`` marks them)."""
    rows = []
    for i in ids:
        payload = {
            "case_id": i,
            "seed": spec.seed,
            "spec_hash": spec.hash,
            "scenario": spec.case(i),
        }
        row = lost_row(payload, RuntimeError("fabricated"))
        rows.append({**row, "lost": False, "cause": "fabricated", "worker": KEPT})
    return rows


def finished_folder(tmp: Path, cases: int = 6, *, consolidate: bool = True) -> tuple[Path, Path]:
    """A campaign folder with a row for every case (as ``campaign`` leaves it) and its spec."""
    spec_file = quick_spec(tmp, cases)
    spec = parse_spec(tomllib.loads(spec_file.read_text()), name="quick")
    out = tmp / "out"
    out.mkdir()
    prepare_folder(spec, out)
    store = ResultStore(out, spec.hash)
    store.append(fabricated_rows(spec, range(cases)))
    if consolidate:
        store.consolidate()
    return out, spec_file


def case_ids(path: Path) -> list[int]:
    return sorted(pq.read_table(path).column("case_id").to_pylist())


CAMPAIGN = ["--no-progress", "--no-dashboard", "--workers", "1"]


# ----------------------------------------------------------------------------------------------
# 1. A lowered case count never deletes rows.


def test_1_rerun_with_fewer_cases_keeps_every_row(tmp_path):
    out, _ = finished_folder(tmp_path, 6)
    fewer = quick_spec(tmp_path, 3, "fewer.toml")
    proc = cli("campaign", str(fewer), "--out", str(out), "--no-report", *CAMPAIGN)
    assert proc.returncode == 0, proc.stderr
    assert case_ids(out / "results.parquet") == list(range(6))
    assert set(pq.read_table(out / "results.parquet").column("worker").to_pylist()) == {KEPT}
    assert "6" in proc.stdout and "only grows" in proc.stdout, proc.stdout
    assert strict_json((out / "campaign.json").read_text())["cases"] == 6


def test_1_unconsolidated_rows_beyond_a_lowered_count_are_kept(tmp_path):
    out, _ = finished_folder(tmp_path, 6, consolidate=False)
    fewer = quick_spec(tmp_path, 2, "fewer.toml")
    proc = cli("campaign", str(fewer), "--out", str(out), "--no-report", *CAMPAIGN)
    assert proc.returncode == 0, proc.stderr
    assert case_ids(out / "results.parquet") == list(range(6))


# ----------------------------------------------------------------------------------------------
# 2. The lock file is never followed nor truncated.


@pytest.mark.parametrize("fresh", [True, False])
def test_2_a_symlinked_lock_is_refused_and_its_target_untouched(tmp_path, fresh):
    victim = write(tmp_path / "victim.txt", "precious\n")
    if fresh:
        out = tmp_path / "out"
        out.mkdir()
        spec_file = quick_spec(tmp_path)
    else:
        out, spec_file = finished_folder(tmp_path)
    before = sorted(p.name for p in out.iterdir())
    (out / ".lock").symlink_to(victim)
    proc = cli("campaign", str(spec_file), "--out", str(out), "--no-report", *CAMPAIGN)
    assert proc.returncode == 2, proc.stderr
    assert ".lock" in proc.stderr and "link" in proc.stderr, proc.stderr
    assert victim.read_text() == "precious\n"
    assert sorted(p.name for p in out.iterdir()) == sorted([*before, ".lock"])
    assert (out / ".lock").is_symlink()


def test_2_an_existing_lock_file_is_not_truncated(tmp_path):
    out, spec_file = finished_folder(tmp_path)
    write(out / ".lock", "someone's text\n")
    proc = cli("campaign", str(spec_file), "--out", str(out), "--no-report", *CAMPAIGN)
    assert proc.returncode == 0, proc.stderr
    assert (out / ".lock").read_text() == "someone's text\n"


def test_2_a_symlinked_state_file_is_refused(tmp_path):
    out, spec_file = finished_folder(tmp_path)
    real = out / "campaign.json"
    kept = tmp_path / "state.json"
    shutil.move(real, kept)
    real.symlink_to(kept)
    text = kept.read_text()
    proc = cli("campaign", str(spec_file), "--out", str(out), "--no-report", *CAMPAIGN)
    assert proc.returncode == 2 and "campaign.json" in proc.stderr, proc.stderr
    assert real.is_symlink() and kept.read_text() == text


# ----------------------------------------------------------------------------------------------
# 3. A seed that no row can hold is refused before any work.


@pytest.mark.parametrize("seed", [2**63, 2**64 + 5])
def test_3_a_seed_beyond_int64_is_refused_at_once(tmp_path, seed):
    spec_file = write(tmp_path / "s.toml", QUICK_SPEC.format(cases=2).replace("seed = 7",
                                                                              f"seed = {seed}"))  # fmt: skip
    out = tmp_path / "out"
    t0 = time.monotonic()
    proc = cli("campaign", str(spec_file), "--out", str(out), *CAMPAIGN, timeout=90)
    assert proc.returncode == 2 and "seed" in proc.stderr, proc.stderr
    assert time.monotonic() - t0 < 30
    assert not out.exists()


# ----------------------------------------------------------------------------------------------
# 4, 5. A scheduler address is checked with a handshake before anything is written.


@contextlib.contextmanager
def http_server():
    """A foreign (non-Dask) server on a free loopback port."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server.server_address[1]
    finally:
        server.shutdown()
        server.server_close()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again when the socket is


def _scheduler_refused(tmp_path: Path, address: str, needle: str, seconds: float,
                       *extra: str) -> subprocess.CompletedProcess:  # fmt: skip
    out = tmp_path / "out"
    t0 = time.monotonic()
    try:
        proc = cli("campaign", str(quick_spec(tmp_path)), "--out", str(out), "--scheduler",
                   address, "--no-progress", *extra, timeout=60)  # fmt: skip
    except subprocess.TimeoutExpired:
        pytest.fail(f"--scheduler {address}: still waiting after 60 s")
    took = time.monotonic() - t0
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert needle in proc.stderr and "--scheduler" in proc.stderr, proc.stderr
    assert took < seconds, took
    assert not out.exists()
    return proc


@pytest.mark.slow
def test_4_a_server_that_is_not_a_dask_scheduler_fails_fast(tmp_path):
    """An HTTP server accepts the connection and never answers Dask's handshake: refused when
    ``--scheduler-timeout`` runs out (2 s here; the default, 10 s, is the same code path)."""
    with http_server() as port:
        proc = _scheduler_refused(tmp_path, f"tcp://127.0.0.1:{port}", "not a Dask scheduler",
                                  30, "--scheduler-timeout", "2")  # fmt: skip
    assert "no Dask handshake in 2 s" in proc.stderr, proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("command", ["campaign", "validate"])
@pytest.mark.parametrize(("extra", "needle"), [
    (["--scheduler-timeout", "2"], "--scheduler-timeout is for --scheduler"),
    (["--scheduler", "tcp://127.0.0.1:8786", "--scheduler-timeout", "0"], "--scheduler-timeout"),
    (["--scheduler", "tcp://127.0.0.1:8786", "--scheduler-timeout", "nan"], "--scheduler-timeout"),
])  # fmt: skip
def test_4_a_bad_scheduler_timeout_is_refused_before_anything_is_written(tmp_path, command,
                                                                        extra, needle):  # fmt: skip
    out = tmp_path / "out"
    first = str(quick_spec(tmp_path)) if command == "campaign" else "paper_k2.5"
    proc = cli(command, first, "--out", str(out), "--no-progress", *extra, timeout=60)
    assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not out.exists()


@pytest.mark.parametrize(
    ("address", "needle", "seconds"),
    [("tcp://127.0.0.1:{closed}", "no Dask scheduler", 30), ("tcp://127.0.0.1:99999", "port", 10),
     ("tcp://127.0.0.1", "port", 10), ("http://127.0.0.1:8786", "tcp://", 10)],
)  # fmt: skip
def test_5_a_closed_or_impossible_scheduler_address_fails_fast(tmp_path, address, needle, seconds):
    _scheduler_refused(tmp_path, address.format(closed=_closed_port()), needle, seconds)


def test_5_validate_checks_its_scheduler_too(tmp_path):
    scenario = write(tmp_path / "short.toml", SHORT)
    out = tmp_path / "v"
    proc = cli("validate", str(scenario), "--out", str(out), "--scheduler",
               f"tcp://127.0.0.1:{_closed_port()}", "--no-progress", timeout=60)  # fmt: skip
    assert proc.returncode == 2 and "--scheduler" in proc.stderr, proc.stderr
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["short.toml"]


# ----------------------------------------------------------------------------------------------
# 6. The case count is bounded, and case files are written as their cases run.


def test_6_a_million_cases_are_refused_before_anything_is_written(tmp_path):
    out = tmp_path / "out"
    proc = cli("campaign", str(quick_spec(tmp_path, 1_000_000)), "--out", str(out), "--limit",
               "1", *CAMPAIGN, timeout=60)  # fmt: skip
    assert proc.returncode == 2 and "cases" in proc.stderr and "at most" in proc.stderr
    assert not out.exists()


@pytest.mark.slow
def test_6_limit_writes_only_the_case_files_it_computes(tmp_path):
    out = tmp_path / "out"
    proc = cli("campaign", str(quick_spec(tmp_path, 100_000)), "--out", str(out), "--limit",
               "2", "--no-report", *CAMPAIGN, timeout=90)  # fmt: skip
    assert proc.returncode == 1, proc.stderr  # incomplete: --limit
    assert sorted(p.name for p in (out / "cases").iterdir()) == ["quick_00000.toml",
                                                                 "quick_00001.toml"]  # fmt: skip
    assert ResultStore(out, strict_json((out / "campaign.json").read_text())["spec_hash"]).done() == {
        0, 1}  # fmt: skip


# ----------------------------------------------------------------------------------------------
# 7. Distribution bounds are checked, not overflowed.


@pytest.mark.parametrize(
    "entry",
    ["[start]\nx = { uniform = [-1.7e308, 1.7e308] }", "[start]\nx = { uniform = [-2e6, 2e6] }",
     "[goal]\ndistance = { loguniform = [1e-300, 1e308] }", "[planner]\neta = { uniform = [0, 2] }",
     "[simulation]\nfriction = { choice = [0.5, 1e9] }", "[start]\npsi = 1e300"],
)  # fmt: skip
def test_7_distribution_bounds_outside_the_supported_range_are_refused(tmp_path, entry):
    spec_file = write(tmp_path / "s.toml", f'name = "s"\nseed = 1\ncases = 2\n{entry}\n')
    out = tmp_path / "out"
    proc = cli("campaign", str(spec_file), "--out", str(out), *CAMPAIGN, timeout=60)
    assert proc.returncode == 2, proc.stderr
    section, key = entry.split("\n")[0].strip("[]"), entry.split("\n")[1].split(" ")[0]
    assert f"[{section}] {key}" in proc.stderr, proc.stderr
    assert not out.exists()


# ----------------------------------------------------------------------------------------------
# 8. A corrupt part or results file is set aside, its cases recomputed, and the report says so.


@pytest.mark.slow
def test_8_corrupt_parquet_files_are_set_aside_and_their_cases_recomputed(tmp_path):
    spec_file = quick_spec(tmp_path, 6)
    spec = parse_spec(tomllib.loads(spec_file.read_text()), name="quick")
    out = tmp_path / "out"
    out.mkdir()
    prepare_folder(spec, out)
    store = ResultStore(out, spec.hash)
    store.append(fabricated_rows(spec, [0, 1, 2]))
    store.consolidate()  # results.parquet: cases 0-2
    store.append(fabricated_rows(spec, [3, 4]))  # part-00000: 3, 4
    store.append(fabricated_rows(spec, [5]))  # part-00001: 5
    for p in (out / "results.parquet", out / "results" / "part-00001.parquet"):
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 2])  # truncated (a crash of another tool, a full disk)
    proc = cli("campaign", str(spec_file), "--out", str(out), *CAMPAIGN, timeout=180)
    assert proc.returncode == 0, proc.stderr
    assert "set aside" in proc.stdout, proc.stdout
    table = pq.read_table(out / "results.parquet")
    assert sorted(table.column("case_id").to_pylist()) == list(range(6))
    workers = dict(zip(table.column("case_id").to_pylist(), table.column("worker").to_pylist(),
                       strict=True))  # fmt: skip
    assert [workers[i] == KEPT for i in range(6)] == [False, False, False, True, True, False]
    aside = sorted(p.name for p in out.rglob("*corrupt*"))
    assert len(aside) == 2, aside  # renamed, never deleted
    report = (out / "report" / "report.md").read_text()
    assert "set aside" in report and "results.parquet" in report


@pytest.mark.slow
def test_8_the_report_s_wilson_interval_holds_the_rate_at_0_and_1():
    """The report of a campaign whose cases all errored crashed ("yerr must not contain negative
    values"): the interval's lower end came out 5.6e-17 above p = 0."""
    from sphere_rotors.batch.report import wilson_interval

    for n in range(1, 500):
        for k in (0, n // 3, n):
            lo, hi = wilson_interval(k, n)
            assert 0 <= lo <= k / n <= hi <= 1, (k, n, lo, hi)


def test_8_an_unreadable_state_file_is_not_overwritten(tmp_path):
    out, spec_file = finished_folder(tmp_path)
    write(out / "campaign.json", '{"truncated": ')
    proc = cli("campaign", str(spec_file), "--out", str(out), "--no-report", *CAMPAIGN)
    assert proc.returncode == 2 and "campaign.json" in proc.stderr
    assert (out / "campaign.json").read_text() == '{"truncated": '


# ----------------------------------------------------------------------------------------------
# A folder started before an option existed resumes (one column fewer).


def test_a_folder_written_before_an_option_column_existed_resumes(tmp_path):
    out, spec_file = finished_folder(tmp_path, 4, consolidate=False)
    part = out / "results" / "part-00000.parquet"
    table = pq.read_table(part)
    missing = "planner_trivial_rate"
    assert missing in table.column_names
    pq.write_table(table.drop_columns([missing]), part)  # as an older version wrote it
    proc = cli("campaign", str(spec_file), "--out", str(out), "--no-report", *CAMPAIGN)
    assert proc.returncode == 0, proc.stderr
    assert missing in proc.stdout, proc.stdout
    result = pq.read_table(out / "results.parquet")
    assert result.column_names == arrow_schema().names
    # null, not the declared default: what an older version did for an option it did not have
    # is unknown (the brief of issue 18's follow-up: missing columns are filled with null)
    assert result.column(missing).to_pylist() == [None] * 4
    assert len(COLUMNS) == len(result.column_names)
    assert set(result.column("worker").to_pylist()) == {KEPT}


def test_a_folder_written_before_a_result_column_existed_resumes(tmp_path):
    out, spec_file = finished_folder(tmp_path, 3, consolidate=False)
    part = out / "results" / "part-00000.parquet"
    pq.write_table(pq.read_table(part).drop_columns(["friction_demand_max"]), part)
    proc = cli("campaign", str(spec_file), "--out", str(out), "--no-report", *CAMPAIGN)
    assert proc.returncode == 0, proc.stderr
    result = pq.read_table(out / "results.parquet")
    assert result.column("friction_demand_max").to_pylist() == [None] * 3
    assert isinstance(result.schema.field("friction_demand_max").type, pa.DataType)


# ----------------------------------------------------------------------------------------------
# The campaign column closed_loop_iterations (issue 18): it was always null (a dict of counts
# per part coerced to an integer).


def test_closed_loop_iterations_is_the_count_of_the_loops_plans():
    """The receding-horizon loop reports {"plans", "stretches"}; the column is its plans."""
    from sphere_rotors.batch.rows import finish_row, outcome_columns
    from sphere_rotors.planning.params import RobotParams
    from sphere_rotors.planning.planner import plan_motion

    plan = plan_motion((0, 0, 0, 0, 0), (0, 0, 0, 0, 0), RobotParams(R=1.0, k=2.5, c=1.0)).plan
    five = [0.0] * 5
    rec = {"status": "passed", "passed": True, "cause": "", "checks_passed": True,
           "gates_passed": True, "final_error": five, "max_error": five, "fidelity_error": five,
           "goal_error": five, "slip_max": 0.0, "slip_rms": 0.0, "momentum_drift": 0.0,
           "realisability_residual": 0.0, "friction_demand_max": 0.0,
           "actuator_force_max": 0.5, "open_loop_reached": True, "mu": 1.0,
           "model": {"k": 2.5, "c": 0.05, "R": 1.0, "planner_k": 2.5},
           "plan": {"status": "converged", "method": "steering", "planner": "steering",
                    "iterations": {"heading": 2, "position": 3},
                    "duration": 1.0, "final_error": 0.0, "position_error": 0.0, "warnings": []},
           "playback": {"status": "completed", "time_scale": 1.0, "steps": 10, "tracked": True},
           "correction_max": 2e-5,
           "open_loop": {"passed": False, "symptoms": [], "final_error": five,
                         "max_error": [0.0, 0.0, 0.0, 2e-3, 0.0]},
           "closed_loop": {"status": "converged", "iterations": {"plans": 6, "stretches": 9},
                           "goal_error": five, "passed": True, "tracking_error": five,
                           "gates_passed": True, "duration": 3.0, "slip_max": 0.0,
                           "friction_demand_max": 0.1, "loop": "realtime",
                           "time_ratio": 1.2, "realtime_factor": 0.3, "replan_ms_median": 20.0,
                           "replan_ms_p99": 40.0, "controller_cpu": 0.9, "overruns": 1,
                           "fallback": "", "hold_time": 2.0, "hold_max_error": 4e-4,
                           "hold_headroom": 0.99, "estimate_margin": 1e-2,
                           "estimator": {"attitude_rms": 1e-3, "attitude_p99": 2e-3,
                                         "position_rms": 1e-4, "position_p99": 2e-4}}}  # fmt: skip
    row = finish_row(outcome_columns(rec, plan, {}))
    assert row["closed_loop_iterations"] == 6
    assert row["closed_loop_status"] == "converged" and row["closed_loop_passed"] is True
    assert row["tracked"] is True and row["open_loop_max_error"] == 2e-3
    # every outcome column of a complete record is filled (what hid the bug: finish_row turns a
    # value of the wrong kind into null); the attribution columns are null unless a campaign
    # runs with --attribute and the case failed (tests/test_attribution.py fills them)
    empty = {k for k, v in row.items() if v is None} - {"error", "traceback"}
    assert not {c for c in empty if not c.startswith(("robot_", "planner_", "sim_", "fault_",
                                                      "feedback_", "optimal_", "start_",
                                                      "goal_", "t_", "seconds", "cpu_",
                                                      "worker", "case_id", "name", "seed",
                                                      "spec_hash", "distance",
                                                      "heading_change",
                                                      "attribution"))}, empty  # fmt: skip


# ----------------------------------------------------------------------------------------------
# 10. The rank of analyze does not depend on the units of R and k.


def _mp_ranks(state, k, R):
    """(growth vector, rank of h1..h5, rank of h1..h4, h6) at 60 digits: mpmath's SVD of the
    brackets evaluated in mpmath, a singular value counting when above 1e-40 of the largest."""
    import mpmath as mp
    import sympy as sp

    from sphere_rotors.planning.controllability import BRACKETS, LENGTH, symbolic_brackets

    symbols, names, mat = symbolic_brackets()
    with mp.workdps(60):
        fn = sp.lambdify(symbols, mat, modules="mpmath")
        M = fn(*[mp.mpf(v) for v in state], mp.mpf(k), mp.mpf(R))

        def rank(cols):
            A = mp.matrix([[M[i, names.index(c)] for c in cols] for i in range(5)])
            sv = sorted((abs(v) for v in mp.svd_r(A, compute_uv=False)), reverse=True)
            return sum(1 for v in sv if v > mp.mpf("1e-40") * sv[0])

        growth, span = [], []
        for length in range(1, 5):
            span += [n for n in BRACKETS if LENGTH[n] == length]
            growth.append(rank(span))
            if growth[-1] == 5:
                break
        return (tuple(growth), rank(["h1", "h2", "h3", "h4", "h5"]),
                rank(["h1", "h2", "h3", "h4", "h6"]))  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(("R", "k"), [(1e3, 1e4), (1.0, 1e4), (1e-3, 1e4), (1e3, 0.0),
                                      (1e-3, 2.5), (1.0, 2.5)])  # fmt: skip
def test_10_the_rank_agrees_with_a_60_digit_computation_over_the_ranges_of_R_and_k(R, k):
    import mpmath as mp

    from sphere_rotors.planning.controllability import analyze
    from sphere_rotors.planning.params import RobotParams

    states = [("0.3", "0.2", "0", "0", "0"), ("1.5", "0.1", "2", "4", "-1"),
              ("0.01", "1.4", "-1", "0", "0")]  # fmt: skip
    with mp.workdps(60):
        states.append((mp.pi / 2, mp.mpf("0.7"), mp.mpf(1), mp.mpf(3), mp.mpf(0)))  # singular
    for st in states:
        rep = analyze([float(v) for v in st], RobotParams(R=R, k=k, c=1.0))
        got = (rep.growth_vector, rep.rank_g12345, rep.rank_with_h6)
        assert got == _mp_ranks(st, k, R), (st, R, k)


@pytest.mark.slow
def test_10_analyze_at_large_k_and_R_is_controllable_and_applies_plan_s_bounds(capsys):
    from sphere_rotors.cli import main

    proc = cli("analyze", "--state", "0.3,0.2,0,0,0", "--k", "1e4", "--R", "1000", "--json")
    rep = strict_json(proc.stdout)
    assert proc.returncode == 0 and rep["controllable"] and rep["growth_vector"] == [2, 3, 5]
    assert rep["rank_g1_to_g5"] == 5 and rep["rank_with_h6"] == 5
    for args, needle in [(["--R", "1e-300"], "--R"), (["--k", "1e308"], "--k"),
                         (["--R", "0"], "--R"), (["--state", "1e300,0,0,0,0"], "ϑ")]:  # fmt: skip
        code = main(["analyze", "--state", "0.3,0.2,0,0,0", *args, "--json"])
        out, err = capsys.readouterr()
        assert code == 2 and needle in err and out == "", (args, err)


# ----------------------------------------------------------------------------------------------
# 9. Busy or equal viewer ports are refused before the run.


@contextlib.contextmanager
def _listening():
    """A foreign program listening on a loopback port."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


@pytest.mark.slow
def test_9_busy_or_equal_serve_ports_are_refused_before_the_run(tmp_path):
    from sphere_rotors.app.viewer import rerun_executable

    if rerun_executable() is None:
        pytest.skip("no Rerun viewer")
    scenario = write(tmp_path / "short.toml", SHORT)
    with _listening() as web, _listening() as grpc:
        cases = [["--web-port", str(web), "--grpc-port", str(grpc)], ["--web-port", str(web)],
                 ["--web-port", "45123", "--grpc-port", "45123"]]  # fmt: skip
        for ports in cases:
            out = tmp_path / "out"
            t0 = time.monotonic()
            proc = cli("play", str(scenario), "--out", str(out), "--serve", *ports, *QUICK)
            assert proc.returncode == 2 and "port" in proc.stderr, (ports, proc.stderr)
            assert time.monotonic() - t0 < 30 and not out.exists()  # before the run
            assert "exited" not in proc.stdout and "serving" not in proc.stdout


def test_9_a_viewer_that_exits_while_a_foreign_program_answers_is_not_started(tmp_path):
    """The ports answer (another program's), but our viewer exits: ViewerError, not a link."""
    from sphere_rotors.app import viewer

    with _listening() as web, _listening() as grpc:
        v = viewer.WebViewer.__new__(viewer.WebViewer)
        v.bind, v.web_port, v.grpc_port, v.proc = viewer.LOOPBACK, web, grpc, None
        v.cmd = [sys.executable, "-c", "import sys, time; time.sleep(0.3); sys.exit(3)"]
        with pytest.raises(viewer.ViewerError, match="exited with code 3"):
            v.start(timeout=10)
        assert v.proc is None


# ----------------------------------------------------------------------------------------------
# 11. Tolerances are in radians and radii.


def test_11_a_small_robot_converges_within_tol_radii(capsys):
    from sphere_rotors.cli import main

    # 3 radii from the goal: with tol in metres the plan stopped 0.94 radii away, "converged"
    code = main(["plan", "--start", "0,0,1,0.003,0", "--goal", "0,0,0,0,0", "--R", "0.001",
                 "--json"])  # fmt: skip
    res = strict_json(capsys.readouterr().out)
    assert code == 0 and res["status"] == "converged"
    x, y = res["final_state"][3:]
    assert math.hypot(x, y) / 1e-3 <= 1e-3, math.hypot(x, y)  # tol 1e-3 radii (1 µm)


def test_11_the_run_gate_compares_positions_in_radii():
    from sphere_rotors.planning.state import error_scale, in_radii

    assert in_radii([0.1, 0.2, 0.3, 2e-3, 4e-3], 1e-3) == pytest.approx((0.1, 0.2, 0.3, 2, 4))
    assert error_scale(2.0).tolist() == [1, 1, 1, 2, 2]


# ----------------------------------------------------------------------------------------------
# 12. A full disk is a message, not a traceback.


def test_12_a_full_disk_while_writing_the_run_is_an_error_and_changes_nothing(
    tmp_path, monkeypatch, capsys
):
    import errno

    from sphere_rotors.cli import main
    from sphere_rotors.io import outputs

    scenario = write(tmp_path / "short.toml", SHORT)
    out = tmp_path / "out"

    def full(self, name, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.path(name)))

    monkeypatch.setattr(outputs.OutputFolder, "write", full)
    code = main(["play", str(scenario), "--out", str(out), *QUICK])
    err = capsys.readouterr().err
    assert code == 1 and "No space left on device" in err and "plan.json" in err, err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["short.toml"]


# ----------------------------------------------------------------------------------------------
# 13. Existing files, long names and closed pipes.


def test_13_write_cases_onto_an_existing_file_is_refused(tmp_path):
    existing = write(tmp_path / "taken", "mine\n")
    proc = cli("campaign", str(quick_spec(tmp_path)), "--write-cases", str(existing))
    assert proc.returncode == 2 and "--write-cases" in proc.stderr and "not a folder" in proc.stderr
    assert existing.read_text() == "mine\n"


@pytest.mark.parametrize("command", ["plan", "play", "validate", "campaign"])
def test_13_a_name_longer_than_the_file_system_allows_is_an_error(tmp_path, command, capsys):
    from sphere_rotors.cli import main

    code = main([command, "a" * 300, "--out", str(tmp_path / "o")] if command != "plan"
                else [command, "a" * 300])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "error:" in err and "File name too long" in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_13_a_reader_that_closes_the_pipe_ends_the_command_quietly(tmp_path):
    proc = subprocess.run(f"{sys.executable} -m sphere_rotors plan paper_k2.5 | head -c 10",
                          shell=True, capture_output=True, text=True, timeout=120,
                          env={**subprocess_env(), "PYTHONUNBUFFERED": "1"})  # fmt: skip
    assert proc.stdout == "scenario  " and proc.stderr == "", proc.stderr
    rc = subprocess.run([sys.executable, "-c", "import subprocess, sys; p = subprocess.Popen("
                         "[sys.executable, '-m', 'sphere_rotors', 'plan', 'paper_k2.5'], "
                         "stdout=subprocess.PIPE, stderr=subprocess.PIPE); p.stdout.close(); "
                         "print(p.wait(), p.stderr.read().decode()[-300:])"],
                        capture_output=True, text=True, timeout=120, env=subprocess_env())  # fmt: skip
    assert rc.stdout.split()[0] == "141", rc.stdout


# ----------------------------------------------------------------------------------------------
# 14. The smaller ones.


def test_14_a_byte_order_mark_is_named(tmp_path, capsys):
    from sphere_rotors.cli import main

    scenario = tmp_path / "bom.toml"
    scenario.write_bytes(b"\xef\xbb\xbf" + SHORT.encode())
    spec = tmp_path / "bomspec.toml"
    spec.write_bytes(b"\xef\xbb\xbf" + QUICK_SPEC.format(cases=2).encode())
    for argv in (["plan", str(scenario)], ["campaign", str(spec), "--out", str(tmp_path / "o")]):
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2 and "byte-order mark" in err, err


@pytest.mark.parametrize(("key", "value"), [("refine_duration", "1e300"),
                                            ("max_rotor_speed", "1e300"),
                                            ("max_rotor_speed", "1e-300"), ("tol", "10")])  # fmt: skip
def test_14_unbounded_planner_values_are_refused(tmp_path, key, value, capsys):
    from sphere_rotors.cli import main

    opt = {"refine_duration": "rotor_effort", "max_rotor_speed": "rotor_effort"}
    extra = f'optimize = "{opt[key]}"\n' if key in opt else ""
    scenario = write(tmp_path / "s.toml", SHORT.replace("tol = 1e-2\n", "")
                     .replace("[planner]\n", f"[planner]\n{extra}{key} = {value}\n"))  # fmt: skip
    code = main(["plan", str(scenario)])
    captured = capsys.readouterr()
    assert code == 2 and key in captured.err and "range" in captured.err, captured.err
    assert len(captured.out) < 200


@pytest.mark.parametrize("command", ["play", "validate", "campaign"])
def test_14_an_empty_out_is_refused(tmp_path, command):
    target = {"play": "paper_k2.5", "validate": "paper_k2.5", "campaign": str(quick_spec(tmp_path))}
    proc = cli(command, target[command], "--out", "", cwd=tmp_path)
    assert proc.returncode == 2 and "--out" in proc.stderr and "empty" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["quick.toml"]


@pytest.mark.slow
def test_14_a_killed_run_s_staging_folder_is_removed_by_the_next_run(tmp_path):
    """A run killed with SIGKILL leaves its staging folder; the next run on the same --out
    removes it, and leaves alone the one of a run that is still alive."""
    from sphere_rotors.io.outputs import OutputFolder

    out = tmp_path / "out"
    stage = ("from sphere_rotors.io.outputs import OutputFolder; import os, sys, time; "
             f"f = OutputFolder({str(out)!r}).__enter__(); f.write('video.mp4', b'x' * 100000); "
             "print(f.stage, flush=True); ")  # fmt: skip
    alive = subprocess.Popen([sys.executable, "-c", stage + "time.sleep(60)"],
                             stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        live = Path(alive.stdout.readline().strip())
        killed = subprocess.run([sys.executable, "-c", stage + "os.kill(os.getpid(), 9)"],
                                capture_output=True, text=True, timeout=60)  # fmt: skip
        dead = Path(killed.stdout.strip())
        assert dead.is_dir() and live.is_dir()
        with OutputFolder(out) as folder:
            folder.write("run.json", "{}")
            folder.commit()
        assert not dead.exists() and live.is_dir()
        assert sorted(p.name for p in out.iterdir()) == [".sphere_rotors.json", "run.json"]
    finally:
        alive.kill()
        alive.wait()


def test_14_a_local_cluster_that_fails_to_start_is_an_error_not_a_traceback(monkeypatch):
    import dask.distributed

    from sphere_rotors.batch.engine import EngineError, dask_client

    def nanny_failed(*a, **kw):
        raise RuntimeError("Nanny failed to start.")

    monkeypatch.setattr(dask.distributed, "LocalCluster", nanny_failed)
    with pytest.raises(EngineError, match=r"did not start.*Nanny failed"), dask_client(None, 1):
        pass


def test_5_a_real_scheduler_passes_the_check_and_one_of_its_workers_does_not():
    from dask.distributed import LocalCluster

    from sphere_rotors.batch.engine import EngineError, check_scheduler

    with LocalCluster(n_workers=1, processes=False, threads_per_worker=1, protocol="tcp://",
                      host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster:  # fmt: skip
        check_scheduler(cluster.scheduler_address)  # no exception: a Dask scheduler answered
        worker = next(iter(cluster.workers.values())).address
        with pytest.raises(EngineError, match="not a Dask scheduler"):
            check_scheduler(worker)


@pytest.mark.slow
@pytest.mark.parametrize("quiet", [True, False])
def test_a_closing_local_cluster_prints_no_traceback(capfd, monkeypatch, quiet):
    """As its worker closes, a plugin logs an error with a traceback, as distributed does when a
    heartbeat in flight meets the closing scheduler (the CI run of stop 29 failed on one)."""
    from dask.distributed import WorkerPlugin

    from sphere_rotors.batch import engine

    class LogsWhileClosing(WorkerPlugin):
        def teardown(self, worker):
            import logging

            try:
                raise OSError("Stream is closed")
            except OSError:
                logging.getLogger("distributed.worker").exception("Failed during heartbeat.")

    if not quiet:  # the check can fail: without the quieting, the plugin's traceback shows
        monkeypatch.setattr(engine, "_quiet_shutdown", lambda: None)
    with engine.dask_client(None, 1, dashboard=False) as client:
        client.register_plugin(LogsWhileClosing(), name="logs-while-closing")
        assert client.submit(sum, [1, 2], pure=False).result() == 3
    err = capfd.readouterr().err
    assert ("Traceback" in err) is not quiet, err[-2000:]
