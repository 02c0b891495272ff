"""Campaigns: spec and case generation, the Dask engine, Parquet streaming, interruption, resume."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from sphere_rotors.app.scenario_files import load_scenario, parse_scenario, toml_text
from sphere_rotors.batch import campaign
from sphere_rotors.batch.campaign import read_results, run_campaign
from sphere_rotors.batch.engine import run_on_dask
from sphere_rotors.batch.report import report_markdown
from sphere_rotors.batch.rows import TIMING_COLUMNS
from sphere_rotors.batch.spec import CampaignError, case_rng, load_spec, parse_spec
from sphere_rotors.batch.store import ResultStore
from sphere_rotors.batch.validation import validate_scenario
from sphere_rotors.cli import main

#: Tiny motions (a few position iterations at tol 1e-2, fixed time scale) so that a case takes
#: about a second of MuJoCo. k's grid puts 0.5 (not a valid k: (0, 1] is excluded) on every
#: third case, which must become an error row.
TINY = """
name = "tiny"
seed = 7
cases = 6

[start]
psi = { uniform = [-0.2, 0.2] }

[goal]
distance = { uniform = [0.05, 0.15] }
bearing = { uniform = ["-pi", "pi"] }

[robot]
k = { grid = [3.0, 4.0, 0.5] }
friction = { uniform = [0.9, 1.1] }

[planner]
eta_law = "constant"
eta = { choice = [0.8, 0.9] }
tol = 1e-2
timing = "quintic"

[simulation]
time_scale = 3
tolerance = 1e-2
"""
N_TINY = 6
BAD_K_CASES = {2, 5}


def tiny_spec(**changes) -> campaign.CampaignSpec:
    data = tomllib.loads(TINY)
    data.update(changes)
    return parse_spec(data)


def reproducible(table) -> list[dict]:
    """Rows without the timing columns, NaN made comparable."""
    rows = table.drop_columns(list(TIMING_COLUMNS)).to_pylist()
    return [{k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
            for r in rows]  # fmt: skip


# ----------------------------------------------------------------------------------------------
# Spec and cases (no Dask)


def test_case_generator_is_the_spawned_child_of_the_seed():
    children = np.random.SeedSequence(7).spawn(N_TINY)
    for i, child in enumerate(children):
        assert np.array_equal(case_rng(7, i).random(4), np.random.default_rng(child).random(4))


def test_a_case_depends_on_the_seed_and_its_id_only():
    spec = tiny_spec()
    more = tiny_spec(cases=50)
    shuffled = parse_spec(dict(reversed(list(tomllib.loads(TINY).items()))))
    other = tiny_spec(seed=8)
    for i in range(N_TINY):
        c = spec.case(i)
        assert c == more.case(i) == shuffled.case(i)
        assert c["start"][2] != other.case(i)["start"][2]
        assert -0.2 <= c["start"][2] <= 0.2 and 0.9 <= c["robot"]["friction"] <= 1.1
        d = math.hypot(c["goal"][3] - c["start"][3], c["goal"][4] - c["start"][4])
        assert 0.05 - 1e-12 <= d <= 0.15 + 1e-12
        assert c["robot"]["k"] == (3.0, 4.0, 0.5)[i % 3]  # the grid, cycled
        assert c["planner"]["eta"] in (0.8, 0.9)
    assert spec.hash == more.hash != other.hash  # raising `cases` extends the same campaign


def test_a_spec_with_the_old_simulation_friction_gives_the_same_campaign():
    # The key moved to [robot]; the old spelling loads (with a warning), and either spelling
    # keeps the hash (a folder resumes) and the draws (friction drawn in its old place, after
    # the planner's keys), so the cases are the very same.
    data = tomllib.loads(TINY)
    old = {**data, "robot": {"k": data["robot"]["k"]},
           "simulation": {**data["simulation"], "friction": data["robot"]["friction"]}}  # fmt: skip
    with pytest.warns(FutureWarning, match=r"\[simulation\] friction is deprecated"):
        before = parse_spec(old)
    after = tiny_spec()
    assert before.hash == after.hash
    assert [before.case(i) for i in range(N_TINY)] == [after.case(i) for i in range(N_TINY)]
    assert [(s, k) for s, k, _ in after.entries][-3:] == [
        ("robot", "friction"),
        ("simulation", "time_scale"),
        ("simulation", "tolerance"),
    ]
    both = {**data, "simulation": {"friction": 1.0}}
    with pytest.raises(CampaignError, match=r"both given"):
        parse_spec(both)


def test_case_files_read_back_as_the_same_scenario(tmp_path):
    spec = tiny_spec()
    assert campaign.write_cases(spec, tmp_path) == N_TINY
    assert campaign.write_cases(spec, tmp_path) == 0  # unchanged files are left alone
    for i in range(N_TINY):
        case = spec.case(i)
        path = tmp_path / f"{spec.case_name(i)}.toml"
        assert tomllib.loads(path.read_text()) == case == tomllib.loads(toml_text(case))
        if i in BAD_K_CASES:
            continue
        assert load_scenario(path) == parse_scenario(case, path=path)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"robot": {"q": 1.0}}, "q"),
        ({"planner": {"max_iterations": {"uniform": [1, 5]}}}, "max_iterations"),
        ({"planner": {"eta": {"normal": [0.5, 0.1]}}}, "eta"),
        ({"robot": {"friction": {"uniform": [2.0, 1.0]}}}, "friction"),
        ({"seed": -1}, "seed"),
        ({"goal": {"x": 1.0, "distance": 1.0}}, "goal"),
    ],
)
def test_bad_specs_are_refused_naming_the_field(change, field):
    data = tomllib.loads(TINY)
    for k, v in change.items():
        data[k] = {**data[k], **v} if isinstance(v, dict) and k in data else v
    with pytest.raises(CampaignError, match=field):
        parse_spec(data)


def test_lost_rows_are_recomputed_and_the_last_good_row_wins(tmp_path):
    """A case lost to workers is not done; its later row replaces it; parts of another spec are
    refused."""
    spec = tiny_spec()
    payload = {"case_id": 1, "seed": spec.seed, "spec_hash": spec.hash, "scenario": spec.case(1)}
    lost = campaign.lost_row(payload, RuntimeError("KilledWorker"))
    assert (
        lost["lost"] and lost["status"] == "error" and lost["start_psi"] == spec.case(1)["start"][2]
    )
    store = ResultStore(tmp_path, spec.hash)
    store.append([lost])
    assert store.done() == set() and store.table().num_rows == 1
    good = {**lost, "lost": False, "status": "failed", "cause": "a reason"}
    store.append([good])
    store.append([{**lost}])  # a later lost row does not hide the good one
    assert store.done() == {1}
    assert store.table().to_pylist()[0]["cause"] == "a reason"
    with pytest.raises(CampaignError, match="another spec"):
        ResultStore(tmp_path, tiny_spec(seed=99).hash).table()


def test_a_folder_written_with_another_column_order_resumes(tmp_path):
    """The option columns come from the declarations, whose order may change between versions:
    a part file with the same columns in another order is read, joined with new parts and
    consolidated (the names and types are what a folder depends on)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from sphere_rotors.batch.rows import arrow_schema

    spec = tiny_spec()
    rows = []
    for i in (0, 1):
        payload = {"case_id": i, "seed": spec.seed, "spec_hash": spec.hash,
                   "scenario": spec.case(i)}  # fmt: skip
        rows.append({**campaign.lost_row(payload, RuntimeError("x")), "lost": False})
    schema = arrow_schema().with_metadata({"spec_hash": spec.hash})
    reordered = pa.schema(list(reversed(list(schema))), metadata=schema.metadata)
    (tmp_path / "results").mkdir()
    old = pa.Table.from_pylist(rows[:1], schema=schema).select(reordered.names)
    pq.write_table(old, tmp_path / "results" / "part-00000.parquet")
    store = ResultStore(tmp_path, spec.hash)
    store.append(rows[1:])
    assert store.done() == {0, 1}
    assert store.table().column_names == schema.names
    store.consolidate()
    assert pq.read_table(tmp_path / "results.parquet").column("case_id").to_pylist() == [0, 1]


def test_the_shipped_example_has_at_least_40_valid_cases():
    spec = load_spec("example")
    assert spec.cases >= 40
    for i in range(spec.cases):
        parse_scenario(spec.case(i))


# ----------------------------------------------------------------------------------------------
# On a local cluster bound to loopback


def _client(workers: int):
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0")  # fmt: skip
    return cluster, Client(cluster)


@pytest.fixture(scope="module")
def two_workers():
    cluster, client = _client(2)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="module")
def full_run(two_workers, tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "run"
    res = run_campaign(tiny_spec(), out, client=two_workers, progress=False, batch=2)
    return res, out


@pytest.mark.slow
def test_a_campaign_has_one_row_per_case_and_errors_are_rows(full_run):
    res, out = full_run
    assert res.complete and res.computed == N_TINY and not res.interrupted
    table = pq.read_table(out / "results.parquet")
    assert table.column("case_id").to_pylist() == list(range(N_TINY))
    assert not list((out / "results").glob("part-*.parquet"))  # consolidated
    rows = table.to_pylist()
    for r in rows:
        if r["case_id"] in BAD_K_CASES:
            assert r["status"] == "error" and not r["passed"]
            assert "ScenarioError" in r["error"] and "k" in r["cause"]
        else:
            assert r["status"] in ("passed", "failed"), r["cause"]
            assert r["plan_status"] and r["steps"] > 0 and len(r["path_x"]) == campaign.PATH_POINTS
            assert r["model_k"] == pytest.approx(r["robot_k"], rel=1e-12)
            # The flattened inputs are the case's, and distance is computed from them.
            d = math.hypot(r["goal_x"] - r["start_x"], r["goal_y"] - r["start_y"])
            assert r["distance"] == pytest.approx(d, abs=1e-15)
    assert sum(r["status"] == "passed" for r in rows) >= 3  # the tiny motions do pass
    # The planner column: the plan that was played, by the name the reports use.
    for r in rows:
        expected = {"optimal": "minimum_time", "steering": "steering", None: None}
        assert r["planner"] == expected[r["plan_method"]], r
    assert {r["planner"] for r in rows if r["status"] != "error"} <= {"steering", "minimum_time"}
    md = report_markdown(table)
    assert "| case | name | planner | status | cause |" in md
    assert "- planner (the plan played): " in md


@pytest.mark.slow
def test_a_case_file_replays_on_its_own_to_the_same_numbers(full_run):
    """The written case file, validated in this process, gives the campaign row's figures."""
    _, out = full_run
    row = next(r for r in read_results(out).to_pylist() if r["status"] == "passed")
    alone = validate_scenario(str(out / "cases" / f"{row['name']}.toml"))
    assert alone["passed"] and max(alone["final_error"]) == row["final_error"]
    assert max(alone["fidelity_error"]) == row["fidelity_error"]
    assert alone["plan"]["final_error"] == row["plan_final_error"]


@pytest.mark.slow
def test_interrupted_then_resumed_on_one_worker_gives_identical_rows(
    full_run, two_workers, tmp_path, monkeypatch
):
    """Ctrl-C after two finished cases loses only the cases in flight; the re-run (on a
    cluster of another size) computes only the missing ones; the rows equal the uninterrupted
    run's except the timing columns."""
    out = tmp_path / "run"
    real = campaign.ProgressBar.update
    seen = []

    def interrupting(self, status):
        real(self, status)
        seen.append(status)
        if len(seen) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(campaign.ProgressBar, "update", interrupting)
    first = run_campaign(tiny_spec(), out, client=two_workers, progress=False, batch=100)
    monkeypatch.setattr(campaign.ProgressBar, "update", real)
    assert first.interrupted and not first.complete and first.computed == 2
    assert not (out / "results.parquet").exists()
    partial = ResultStore(out, tiny_spec().hash).table()
    assert partial.num_rows == 2  # flushed on the interrupt, although batch was 100

    cluster, one = _client(1)
    try:
        second = run_campaign(tiny_spec(), out, client=one, progress=False)
    finally:
        one.close()
        cluster.close()
    assert second.complete and second.skipped == 2 and second.computed == N_TINY - 2
    assert sum(second.totals.values()) == N_TINY  # the first run's two rows counted too
    assert sum(second.counts.values()) == N_TINY - 2
    assert len({w for w in read_results(out).column("worker").to_pylist()}) >= 2
    assert reproducible(read_results(out)) == reproducible(read_results(full_run[1]))


@pytest.mark.slow
def test_sigterm_to_the_command_keeps_the_finished_rows_and_the_rerun_completes(
    full_run, two_workers, tmp_path
):
    """The real command in a subprocess, stopped with SIGTERM once two rows are on disk: it
    exits 130 having written what finished; the resumed campaign equals the uninterrupted one."""
    spec_file = tmp_path / "tiny.toml"
    spec_file.write_text(TINY)
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(Path(campaign.__file__).parents[1])}
    cmd = [sys.executable, "-m", "sphere_rotors", "campaign", str(spec_file), "--out", str(out),
           "--workers", "1", "--batch", "1", "--no-progress", "--no-dashboard", "--no-report"]  # fmt: skip
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    store = ResultStore(out, tiny_spec().hash)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "results").is_dir() and store.table().num_rows >= 2:
                break
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        log = proc.communicate(timeout=60)[0].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, log
    done = store.table().num_rows
    assert 2 <= done < N_TINY and "interrupted" in log
    res = run_campaign(tiny_spec(), out, client=two_workers, progress=False)
    assert res.complete and res.skipped == done and res.computed == N_TINY - done
    assert reproducible(read_results(out)) == reproducible(read_results(full_run[1]))


def test_a_worker_that_dies_is_replaced_and_its_task_rerun(two_workers, tmp_path):
    marker = tmp_path / "died-once"

    def dies_once(x):
        import os as _os

        if not _os.path.exists(marker):
            open(marker, "w").close()
            _os._exit(1)  # the worker process dies mid-task
        return x * 2

    got = dict((i, (r, e)) for i, r, e in run_on_dask(two_workers, dies_once, [1, 2, 3]))
    assert marker.exists()
    assert got == {0: (2, None), 1: (4, None), 2: (6, None)}


def _static_strips(path: Path, entity: str) -> list:
    from rerun.chunk import RrdReader

    for ch in RrdReader(path).stream():
        rb = ch.to_record_batch()
        if rb.schema.metadata.get(b"rerun:entity_path", b"").decode() == entity:
            return rb.column("LineStrips3D:strips")[rb.num_rows - 1].as_py()
    raise AssertionError(f"no {entity} in {path}")


@pytest.mark.slow
def test_the_command_resumes_a_complete_campaign_and_writes_the_report(full_run, tmp_path):
    """A re-run of the finished campaign computes nothing (no cluster is started) and writes the
    report; a changed spec is refused with exit code 2."""
    _, out = full_run
    spec_file = tmp_path / "tiny.toml"
    spec_file.write_text(TINY)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["campaign", str(spec_file), "--out", str(out), "--json", "--no-progress"])
    summary = json.loads(buf.getvalue())
    assert code == 0 and summary["computed"] == 0 and summary["skipped"] == N_TINY
    report = Path(summary["report"])
    for name in ("report.md", "summary.json", "contact_paths.rrd", "success_vs_distance.png",
                 "success_vs_k.png", "success_vs_friction.png", "errors.png", "timings.png"):  # fmt: skip
        assert (report.parent / name).stat().st_size > 0, name
    figures = json.loads((report.parent / "summary.json").read_text())
    rows = read_results(out).to_pylist()
    # The counts are the campaign's (its rows), not this run's (which computed nothing).
    for status in ("passed", "failed", "error"):
        assert summary[status] == sum(r["status"] == status for r in rows), status
    assert summary["rows"] == N_TINY and summary["error"] == len(BAD_K_CASES)
    assert summary["this_run"] == {"computed": 0, "passed": 0, "failed": 0, "error": 0}
    assert figures["counts"]["error"] == len(BAD_K_CASES)
    assert figures["success_rate"] == sum(r["passed"] for r in rows) / N_TINY
    assert "| 0.5 | 2 | 0 | 0.00 |" in report.read_text()  # the invalid k never passes
    # The overlay holds every passed case's planned contact path on the plane, as in the rows.
    strips = _static_strips(report.parent / "contact_paths.rrd", "/world/paths/passed")
    passed = [r for r in rows if r["status"] == "passed"]
    assert len(strips) == len(passed)
    for strip, r in zip(strips, passed, strict=True):
        xyz = np.asarray(strip)
        assert np.array_equal(xyz[:, 0], np.float32(r["path_x"]).astype(float))
        assert np.array_equal(xyz[:, 1], np.float32(r["path_y"]).astype(float))

    spec_file.write_text(TINY.replace("seed = 7", "seed = 9"))
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["campaign", str(spec_file), "--out", str(out), "--no-progress"])
    assert code == 2 and "spec changed" in err.getvalue()
    assert os.path.exists(out / "results.parquet")


def test_messages_during_the_bar_get_a_line_of_their_own(monkeypatch):
    """A message said while the progress bar is drawn (stdout and the bar's stderr on one
    terminal) is not appended to the bar's line: the bar is cleared first and redrawn after."""
    term = io.StringIO()
    monkeypatch.setattr(sys, "stderr", term)
    bar = campaign.ProgressBar(4, initial=1)
    bar.update("passed")
    bar.write(lambda m: print(m, file=term), "resuming: 1 of 4 cases already done")
    bar.update("failed")
    bar.close()
    text = term.getvalue()
    assert "cases" in text  # the bar was drawn
    pieces = [p.strip() for p in text.replace("\r", "\n").split("\n")]
    assert "resuming: 1 of 4 cases already done" in pieces, text


@pytest.mark.parametrize(("k", "n"), [(0, 1), (0, 10), (3, 10), (7, 10), (10, 10), (41, 57)])
def test_the_success_interval_is_wilsons_score_interval(k, n):
    """scipy's Wilson interval against Wilson's (1927) closed form at z = Φ⁻¹(0.975)."""
    from scipy.stats import norm

    from sphere_rotors.batch.report import wilson_interval

    z, p = norm.ppf(0.975), k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(max(0.0, centre - half), abs=1e-12)
    assert hi == pytest.approx(min(1.0, centre + half), abs=1e-12)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_every_numeric_column_carries_its_unit():
    """The Parquet fields of the rows name their unit (field metadata ``unit``): every float
    and list column, with the units of the state and of the options' declarations."""
    from sphere_rotors.batch.rows import COLUMNS, arrow_schema

    schema = arrow_schema()
    kinds = dict(COLUMNS)
    unit = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in schema}
    assert [n for n, k in kinds.items() if k in ("float", "list") and not unit[n]] == []
    assert unit["start_theta"] == "rad" and unit["goal_y"] == "m" and unit["path_x"] == "m"
    assert unit["slip_max"] == "m/s" and unit["plan_duration"] == "s"
    assert unit["planner_dT"] == "s" and unit["robot_R"] == "m" and unit["planner_eta"] == "1"
    assert unit["case_id"] == "" and unit["status"] == ""  # labels and ids have none


def test_the_optimiser_options_are_spec_keys_and_columns():
    from sphere_rotors.batch.rows import COLUMN_UNITS, COLUMNS, input_columns

    data = tomllib.loads(TINY)
    spec = parse_spec({**data, "optimal": {"time_cap": {"uniform": [1.5, 2.5]}}})
    kinds = dict(COLUMNS)
    assert kinds["optimal_time_cap"] == "float" and kinds["optimal_intervals"] == "int"
    assert COLUMN_UNITS["optimal_time_slack"] == "s"
    case = {"case_id": 0, "seed": spec.seed, "scenario": spec.case(0)}
    row = input_columns(case)
    assert 1.5 <= row["optimal_time_cap"] <= 2.5 and row["optimal_intervals"] == 16
    assert parse_scenario(spec.case(0)).optimal.time_cap == row["optimal_time_cap"]
    # The new section draws after the others it follows: the earlier draws are unchanged.
    assert [spec.case(i)["start"] for i in range(N_TINY)] == [
        tiny_spec().case(i)["start"] for i in range(N_TINY)
    ]
