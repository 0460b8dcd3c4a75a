"""Speed of the Python package against the Rust it wraps, side by side in
one run (medians; the machine's speed drifts, the ratios are what count):

* ``locate_batch`` on paper cases given as dicts against ``ctls-radar
  locate --batch`` on the same cases as JSON Lines (a child process, its
  output to /dev/null), both on all cores and on one thread;
* ``locate_arrays`` on one planar case of P targets against the same case
  solved in-process in Rust (``ctls-bench in-process``, which excludes
  reading the case as ``locate_arrays`` does).

    python ctls-py/bench.py --cli target/release/ctls-radar --bench target/release/ctls-bench
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from ctls import radar


def median_time(f, rounds):
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def batch_rows(cli, cases, rounds, workdir):
    dicts = [radar.simulate(scenario="paper", seed=s) for s in range(cases)]
    path = os.path.join(workdir, "cases.jsonl")
    with open(path, "w") as f:
        for c in dicts:
            f.write(json.dumps(c) + "\n")
    rows = []
    for jobs in (None, 1):
        flags = [] if jobs is None else ["--jobs", str(jobs)]

        def run_cli():
            subprocess.run([cli, "locate", "--batch", path, *flags], stdout=subprocess.DEVNULL, check=False)

        def run_py():
            radar.locate_batch(dicts, jobs=jobs)

        run_cli(), run_py()  # warm caches and pages
        py, rs = [], []
        for _ in range(rounds):  # alternate, so drift hits both alike
            py.append(median_time(run_py, 1))
            rs.append(median_time(run_cli, 1))
        p, r = statistics.median(py), statistics.median(rs)
        rows.append(dict(what=f"locate_batch, {cases} paper dicts, jobs={jobs or 'all'}",
                         python_ms=p * 1e3, rust_ms=r * 1e3, ratio=p / r,
                         python_us_per_case=p / cases * 1e6, rust_us_per_case=r / cases * 1e6))
    return rows


def arrays_row(bench, targets, rounds, workdir):
    case = radar.simulate(scenario="random", seed=3, transmitters=10, targets=targets, ranges=True)
    path = os.path.join(workdir, "large.json")
    with open(path, "w") as f:
        json.dump(case, f)
    a = radar.case_arrays(case)
    assert radar.locate_arrays(**a)["converged"]
    py, rs = [], []
    for _ in range(3):
        py.append(median_time(lambda: radar.locate_arrays(**a), rounds))
        out = subprocess.run([bench, "in-process", "--case", path, "--rounds", str(rounds)],
                             capture_output=True, text=True, check=True).stdout
        rs.append(json.loads(out)["median_ms"] / 1e3)
    p, r = statistics.median(py), statistics.median(rs)
    return dict(what=f"locate_arrays, P = {targets}, M = 10", python_ms=p * 1e3, rust_ms=r * 1e3, ratio=p / r,
                python_us_per_case=None, rust_us_per_case=None)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cli", required=True, help="the ctls-radar binary")
    ap.add_argument("--bench", required=True, help="the ctls-bench binary (for in-process)")
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--targets", type=int, default=5000)
    ap.add_argument("--json", action="store_true", help="one JSON object per row")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        rows = batch_rows(args.cli, args.cases, args.rounds, d)
        rows.append(arrays_row(args.bench, args.targets, args.rounds, d))
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return
    print(f"{os.cpu_count()} cores; medians of {args.rounds} alternated rounds\n")
    print("| what | Python (ms) | Rust (ms) | Python / Rust |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['what']} | {r['python_ms']:.1f} | {r['rust_ms']:.1f} | {r['ratio']:.3f} |")


if __name__ == "__main__":
    sys.exit(main())
