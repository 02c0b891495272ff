"""Benchmark the campaign engine: the same campaign on 2 Dask workers against 1, and the
scheduling overhead.

Runs the shipped ``example`` campaign (or ``--spec``; ``--cases`` of them) twice through
:func:`sphere_rotors.batch.campaign.run_campaign`, Parquet streaming included, on local clusters of 1
and 2 worker processes that are started and warmed up (sphere_rotors and MuJoCo imported, one
robot built) before the clock starts. Prints, from this one run:

- the speed-up, wall(1 worker) / wall(2 workers): bar ≥ 1.8;
- the scheduling overhead, (workers × wall − Σ per-case compute) / Σ per-case compute, where a
  case's compute is the wall time of :func:`~sphere_rotors.batch.campaign.run_case` measured inside the
  worker: bar ≤ 5 % on each cluster (on 2 workers it includes the idle tail of the last case);
- whether the two runs gave identical rows (timing columns excluded).

Timings need an otherwise idle machine: the per-case CPU seconds are printed next to the wall
seconds so that contention from other processes shows. Exit code 1 on a FAIL unless
``--no-fail``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

SPEEDUP_BAR = 1.8
OVERHEAD_BAR = 0.05


def _warm() -> float:
    """On a worker: import the pipeline and build one robot (what a first case would pay)."""
    t = time.perf_counter()
    from sphere_rotors.simulation.robot import build_robot

    build_robot(k=3.0)
    return time.perf_counter() - t


def run_on(workers: int, spec, out: Path) -> dict:
    """The campaign on a fresh local cluster of ``workers`` processes; timings and rows."""
    import numpy as np
    from dask.distributed import Client, LocalCluster

    from sphere_rotors.batch.campaign import read_results, run_campaign

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0")  # fmt: skip
    try:
        with Client(cluster) as client:
            client.wait_for_workers(workers)
            client.run(_warm)
            res = run_campaign(spec, out, client=client, progress=False, batch=8)
    finally:
        cluster.close()
    table = read_results(out)
    compute = float(np.nansum(table.column("seconds").to_numpy(zero_copy_only=False)))
    cpu = float(np.nansum(table.column("cpu_seconds").to_numpy(zero_copy_only=False)))
    return {"wall": res.seconds, "compute": compute, "cpu": cpu, "table": table,
            "complete": res.complete, "workers": workers}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", default="example", help="campaign spec (default: example)")
    parser.add_argument("--cases", type=int, default=40, help="cases to run (default 40)")
    parser.add_argument("--no-fail", action="store_true", help="always exit 0")
    args = parser.parse_args(argv)

    from dataclasses import replace

    from sphere_rotors.batch.campaign import TIMING_COLUMNS, load_spec

    spec = load_spec(args.spec)
    spec = replace(spec, cases=args.cases)
    with tempfile.TemporaryDirectory(prefix="bench_campaign_") as tmp:
        runs = [run_on(w, spec, Path(tmp) / f"w{w}") for w in (1, 2)]
    one, two = runs
    same = (one["table"].drop_columns(list(TIMING_COLUMNS)).to_pylist()
            == two["table"].drop_columns(list(TIMING_COLUMNS)).to_pylist())  # fmt: skip
    print(f"campaign {spec.name}: {spec.cases} cases, identical rows on 1 and 2 workers: {same}")
    ok = same and one["complete"] and two["complete"]
    for r in runs:
        over = (r["workers"] * r["wall"] - r["compute"]) / r["compute"]
        r["overhead"] = over
        share = r["cpu"] / (r["workers"] * r["wall"])
        print(f"{r['workers']} worker(s): wall {r['wall']:.2f} s, Σ case compute "
              f"{r['compute']:.2f} s (Σ CPU {r['cpu']:.2f} s), overhead {100 * over:.2f} %, "
              f"CPU share per worker {100 * share:.0f} % (below ~95 %: the machine is busy)")  # fmt: skip
    ratio = one["wall"] / two["wall"]
    line = "PASS" if ratio >= SPEEDUP_BAR else "FAIL"
    ok &= line == "PASS"
    print(f"{line} speed-up 2 workers vs 1 = {ratio:.2f} ≥ {SPEEDUP_BAR}")
    for r in runs:
        line = "PASS" if r["overhead"] <= OVERHEAD_BAR else "FAIL"
        ok &= line == "PASS"
        print(f"{line} scheduling overhead on {r['workers']} worker(s) = "
              f"{100 * r['overhead']:.2f} % ≤ {100 * OVERHEAD_BAR:.0f} %")  # fmt: skip
    return 0 if ok or args.no_fail else 1


if __name__ == "__main__":
    sys.exit(main())
