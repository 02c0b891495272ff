"""Hypothesis fuzz of the scenario loader, the campaign spec parser and the command-line parsers
(plan, analyze, play, validate, campaign): exit codes 0/1/2 as docs/guide/command-line.md says, never a
traceback, nothing written outside --out, and every output file parses as strict JSON."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sphere_rotors.cli import main
from sphere_rotors.io.scenario_files import Scenario, ScenarioError, load_scenario

from .support import strict_json

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
TINY = """name = "tiny"
start = [0, 0, 0.15, 0.05, 0.05]
goal = [0, 0, 0, 0, 0]
[planner]
tol = 2e-2
[simulation]
tolerance = 2e-2
fidelity_tolerance = 2e-2
time_scale = 3.0
"""

# -- values a user might type, good and bad

NUMBERS = st.one_of(
    st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 1e-300, 1e300, 2.5, 0.6, 1e-3, 100]),
)  # fmt: skip
EXPRESSIONS = st.sampled_from(["pi", "3*pi/4", "-pi/2", "pi/0", "2**0.5", "(-8)**(1/3)", "1e999",
                               "__import__('os')", "x", "", " ", "1,2", "-" * 300 + "1", "True",
                               "0+" * 150 + "0", "((((((((((((((((((((((1))))))))))))))))))))))"])  # fmt: skip
VALUES = st.one_of(NUMBERS, EXPRESSIONS, st.booleans(), st.text(max_size=12))
STATES = st.one_of(
    st.lists(st.one_of(NUMBERS, EXPRESSIONS), min_size=0, max_size=7),
    st.just([0, 0, 0.2, 0.1, 0.1]), st.just([0, 0, "3*pi/4", 2, 2]), VALUES,
)  # fmt: skip
SECTION_KEYS = {
    "robot": ["k", "c", "R", "friction", "mass"],
    "planner": ["eta", "dT", "tol", "max_iterations", "timing", "max_step", "wrap_heading", "nope"],
    "simulation": ["closed_loop", "planner_k_scale", "friction", "tolerance", "time_scale",
                   "actuator", "colour"],
}  # fmt: skip


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v))  # a TOML basic string


@st.composite
def scenario_texts(draw) -> str:
    if draw(st.integers(0, 9)) == 0:  # raw junk now and then
        return draw(st.text(max_size=200))
    lines = []
    if draw(st.booleans()):
        lines.append(f"name = {_toml_value(draw(st.one_of(st.text(max_size=20), VALUES)))}")
    for key in ("start", "goal"):
        if draw(st.integers(0, 5)):
            lines.append(f"{key} = {_toml_value(draw(STATES))}")
    lines += _sections(draw, SECTION_KEYS, lambda: _toml_value(draw(VALUES)))
    return "\n".join(lines) + "\n"


def _sections(draw, keys_of: dict, value) -> list[str]:
    """TOML tables of up to three drawn keys each, their values from ``value()``."""
    lines = []
    for section, keys in keys_of.items():
        chosen = draw(st.lists(st.sampled_from(keys), max_size=3, unique=True))
        if chosen:
            lines.append(f"[{section}]")
            lines += [f"{k} = {value()}" for k in chosen]
    return lines


@SETTINGS
@given(scenario_texts())
def test_the_scenario_loader_returns_or_names_the_problem(text):
    sc = _loaded(text, load_scenario, ScenarioError)
    if sc is not None:
        assert isinstance(sc, Scenario) and len(sc.start) == 5
        assert all(math.isfinite(v) for v in sc.start + sc.goal)


def _loaded(text: str, loader, error: type):
    """``loader(path)`` of ``text`` written to a file, or None when it raised ``error`` with a
    message (any other exception fails the test)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.toml"
        path.write_text(text, encoding="utf-8")
        try:
            return loader(path)
        except error as e:
            assert str(e)
            return None


def _run(argv: list[str], cwd: str | None = None) -> tuple[int, str, str]:
    """``main(argv)`` (in ``cwd``): exit code, standard output and error."""
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    if cwd is not None:
        os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as e:  # argparse's own usage errors and --help
                code = int(e.code or 0)
    finally:
        os.chdir(here)
    return code, out.getvalue(), err.getvalue()


TOKENS = st.one_of(
    st.sampled_from(["0,0,0.2,0.1,0.1", "0,0,3*pi/4,2,2", "0,0,0,0,0", "-pi/2,0,0,0,0",
                     "0,,0,0,0", "0,0,0,0,0,", "pi/2,0,0,0,0", "0,0,1e300,0,0", "nan,0,0,0,0",
                     "2.5", "0", "-1", "0.6", "1e-3", "abc", "1e9", "99999999999999999999",
                     "quintic", "cubic"]),
    EXPRESSIONS,
)  # fmt: skip
PLAN_OPTIONS = ["--start", "--goal", "--k", "--c", "--R", "--eta", "--dT", "--tol",
                "--max-iterations", "--timing", "--max-step"]  # fmt: skip


@st.composite
def plan_argvs(draw) -> list[str]:
    command = draw(st.sampled_from(["plan", "analyze"]))
    argv = [command]
    if command == "plan" and draw(st.booleans()):
        argv.append(draw(st.sampled_from(["paper_k2.5", "general", "nope", "/no/such.toml"])))
    options = ["--state", "--k", "--R"] if command == "analyze" else PLAN_OPTIONS
    for opt in draw(st.lists(st.sampled_from(options), max_size=5, unique=True)):
        argv += [opt, draw(TOKENS)]
    if draw(st.booleans()):
        argv.append("--json")
    return argv


@pytest.mark.slow
@SETTINGS
@given(plan_argvs())
def test_plan_and_analyze_exit_0_1_or_2_and_write_nothing(argv):
    """0: done; 1: ``plan``'s plan did not converge (printed all the same); 2: bad input."""
    with tempfile.TemporaryDirectory() as tmp:
        code, out, err = _run(argv, tmp)
        assert code in ((0, 1, 2) if argv[0] == "plan" else (0, 2)), (argv, code, err[-500:])
        assert "Traceback" not in err
        assert os.listdir(tmp) == []
        if code in (0, 1) and "--json" in argv:
            strict_json(out)
        if code == 2:
            assert "error" in err


@st.composite
def run_argvs(draw, scenario: str) -> list[str]:
    command = draw(st.sampled_from(["play", "validate"]))
    argv = [command, draw(st.sampled_from([scenario, scenario, "nope", "bad.toml", "/x/y.toml"]))]
    argv += ["--out", draw(st.sampled_from(["out/run", "out", "out/../out/r2", "scenario.toml",
                                            "/proc/nope/x"]))]  # fmt: skip
    if command == "play":
        argv += ["--no-video", "--no-progress"]
        for opt, vals in (
            ("--time-scale", ["0", "1e9", "abc", "-1", "50"]),
            ("--fps", ["0", "1e6", "x"]),
            ("--save", ["out/x.rrd", "out", "x.txt"]),
        ):
            if draw(st.integers(0, 3)) == 0:
                argv += [opt, draw(st.sampled_from(vals))]
    elif draw(st.booleans()):
        argv.append("--json")
    return argv


@pytest.mark.slow
@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(st.data())
def test_play_and_validate_write_only_inside_out_and_strict_json(data):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "scenario.toml").write_text(TINY, encoding="utf-8")
        (root / "bad.toml").write_text("start = [0, 0,\n", encoding="utf-8")
        argv = data.draw(run_argvs("scenario.toml"))
        code, out, err = _run(argv, tmp)
        assert code in (0, 1, 2), (argv, code, err[-500:])
        assert "Traceback" not in err
        assert {p.name for p in root.iterdir()} <= {"scenario.toml", "bad.toml", "out"}, argv
        for p in (root / "out").rglob("*.json") if (root / "out").exists() else ():
            strict_json(p.read_text(encoding="utf-8"))
        if code == 2:
            assert "error" in err
        if "--json" in argv and code in (0, 1):
            strict_json(out)


# -- campaign specs and the campaign command

SPEC_KEYS = {
    "start": ["theta", "phi", "psi", "x", "y", "z"],
    "goal": ["psi", "x", "y", "distance", "bearing"],
    "robot": ["k", "c", "R", "friction"],
    "planner": ["eta", "tol", "timing", "max_iterations", "refine_duration", "nope"],
    "simulation": ["friction", "tolerance", "closed_loop", "actuator"],
}  # fmt: skip
BOUNDS = st.one_of(NUMBERS, st.sampled_from(["pi", "-pi", "1e999"]))


def _inline(v) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_inline(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):  # a mixture's [weight, distribution] pairs hold tables
        return "[" + ", ".join(_inline(x) for x in v) + "]"
    return _toml_value(v)


DISTRIBUTIONS = st.one_of(
    VALUES,
    st.builds(lambda a, b: {"uniform": [a, b]}, BOUNDS, BOUNDS),
    st.builds(lambda a, b: {"loguniform": [a, b]}, BOUNDS, BOUNDS),
    st.builds(lambda v: {"choice": v}, st.lists(VALUES, max_size=4)),
    st.builds(lambda v: {"grid": v}, st.lists(NUMBERS, max_size=4)),
    st.builds(lambda v: {"normal": v}, VALUES),
    st.builds(lambda w, a, b: {"mixture": [[w, {"uniform": [a, b]}], [1 - w, a]]},
              NUMBERS, BOUNDS, BOUNDS),
    st.builds(lambda v: {"mixture": v}, st.lists(st.lists(VALUES, max_size=3), max_size=3)),
)  # fmt: skip


@st.composite
def spec_texts(draw) -> str:
    if draw(st.integers(0, 12)) == 0:
        return draw(st.text(max_size=200))
    lines = []
    if draw(st.integers(0, 5)):
        lines.append(f"seed = {_toml_value(draw(st.one_of(st.integers(-5, 2**64), VALUES)))}")
    if draw(st.integers(0, 5)):
        cases = st.one_of(st.integers(-2, 4), st.sampled_from([10**5, 10**6, 2**70]), VALUES)
        lines.append(f"cases = {_toml_value(draw(cases))}")
    if draw(st.integers(0, 8)) == 0:
        lines.append(f"name = {_toml_value(draw(st.one_of(st.text(max_size=12), VALUES)))}")
    lines += _sections(draw, SPEC_KEYS, lambda: _inline(draw(DISTRIBUTIONS)))
    return "\n".join(lines) + "\n"


def _finite(v) -> bool:
    if isinstance(v, dict):
        return all(_finite(x) for x in v.values())
    if isinstance(v, list):
        return all(_finite(x) for x in v)
    return not isinstance(v, float) or math.isfinite(v)


@pytest.mark.slow
@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(spec_texts())
def test_a_campaign_spec_is_refused_with_a_reason_or_gives_finite_valid_cases(text):
    """Parsing refuses with a CampaignError naming the problem, or every case drawn (the first,
    the last and a middle one) is a finite scenario dict that the TOML writer writes and the
    scenario parser reads back or refuses with a ScenarioError (an error row, not a crash)."""
    from sphere_rotors.batch.spec import CampaignError, load_spec
    from sphere_rotors.io.scenario_files import parse_scenario, toml_text

    spec = _loaded(text, load_spec, CampaignError)
    if spec is None:
        return
    assert 1 <= spec.cases <= 100_000 and 0 <= spec.seed < 2**63
    for i in sorted({0, spec.cases // 2, spec.cases - 1}):
        case = spec.case(i)
        assert _finite(case), case
        toml_text(case)
        with contextlib.suppress(ScenarioError):
            parse_scenario(case)


#: Every case of this spec is an instant error row (k in (0, 1) has no valid robot).
QUICK_SPEC = """name = "quick"
seed = 3
cases = 3
[start]
psi = { uniform = [-0.2, 0.2] }
[robot]
k = { choice = [0.5, 0.7] }
"""


@st.composite
def campaign_argvs(draw) -> list[str]:
    argv = ["campaign", draw(st.sampled_from(["quick.toml", "quick.toml", "bad.toml", "nope",
                                              "example.toml", ""]))]  # fmt: skip
    if draw(st.integers(0, 4)):
        argv += ["--out", draw(st.sampled_from(["out/c", "out/c", "out", "quick.toml", "",
                                                "/proc/nope/x"]))]  # fmt: skip
    for opt, vals in (
        ("--workers", ["0", "-1", "1", "x", "1e3"]),
        ("--retries", ["-1", "0", "3", "y"]),
        ("--batch", ["0", "1", "2", "1.5"]),
        ("--limit", ["0", "1", "2", "-3", "99999999999999999999"]),
        ("--scheduler", ["http://127.0.0.1:8786", "tcp://127.0.0.1", "tcp://127.0.0.1:99999",
                         "tcp://:1", "tcp://127.0.0.1:x", "", "tcp://no-such-host.invalid:8786"]),
        ("--write-cases", ["out/cases", "quick.toml", ""]),
    ):  # fmt: skip
        if draw(st.integers(0, 4)) == 0:
            argv += [opt, draw(st.sampled_from(vals))]
    for flag in ("--json", "--no-report", "--no-progress", "--no-dashboard"):
        if draw(st.booleans()):
            argv.append(flag)
    return argv


@settings(max_examples=15, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(st.data())
def test_campaign_exits_0_1_or_2_writes_only_inside_out_and_keeps_its_rows(data):
    """The campaign command under drawn options, on an in-process Dask cluster (threads: the
    options, the store and the engine are what is fuzzed, not the worker processes)."""
    import pyarrow.parquet as pq
    from dask.distributed import Client

    from sphere_rotors.batch import campaign

    argv = data.draw(campaign_argvs())
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "quick.toml").write_text(QUICK_SPEC, encoding="utf-8")
        (root / "bad.toml").write_text("seed = [\n", encoding="utf-8")

        @contextlib.contextmanager
        def threads(scheduler=None, workers=None, **kw):
            with Client(processes=False, n_workers=1, threads_per_worker=1,
                        dashboard_address=None) as client:  # fmt: skip
                yield client

        real = campaign.dask_client
        campaign.dask_client = threads
        try:
            code, out, err = _run(argv, tmp)
        finally:
            campaign.dask_client = real
        assert code in (0, 1, 2), (argv, code, err[-500:])
        assert "Traceback" not in err and "Traceback" not in out, err[-2000:]
        assert {p.name for p in root.iterdir()} <= {"quick.toml", "bad.toml", "out"}, argv
        if code == 2:
            assert "error" in err
        if "--json" in argv and code in (0, 1):
            strict_json(out)
        results = root / "out" / "c" / "results.parquet"
        if code == 0 and "--write-cases" not in argv and results.exists():
            assert sorted(pq.read_table(results).column("case_id").to_pylist()) == [0, 1, 2]
