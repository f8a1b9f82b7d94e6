"""Make the measurement records that the documentation's tables are generated from.

Each record is one JSON file in this directory: the command that made it, when (UTC, at its
start), on which machine, the machine's load average before and after, the git commit it ran
on, its wall time, and the command's own JSON output (``result``). ``docs/_ext/ehd_docs.py``
reads them when the pages are built; nothing in the pages is typed from them by hand.

    python3 docs/records/record.py reduced-bench   # python3 -m ehd_reduced bench --json
                                                   # (and docs/work_precision.png from the same run)
    python3 docs/records/record.py memory          # ehd_reduced.memory.measure, the memory table's rows
    python3 docs/records/record.py bench3d-ns      # docker/run python3 -m ehd3d bench ... (Navier-Stokes)
    python3 docs/records/record.py bench3d-film    # the same with the lubrication film, 1 and 2 ranks

Run from the checkout's top level (``reduced-bench`` with a Python that has matplotlib, for
the plot), one at a time and on an otherwise idle machine if the times are to mean anything (on
a shared one: ``flock /tmp/ehd-heavy.lock python3 ...``). The 3D benches run the coarse and
medium levels by default (a few minutes, about a GB); ``--levels coarse medium fine`` adds the
fine level (several minutes per run and up to about 10 GB on 2 ranks). ``--from FILE --date ISO
--seconds S --load L1 L5 L15`` wraps the JSON output of a run that was already made instead of
running it again (then correct the record's ``command`` if that run's differed).
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]

#: the memory table's rows: (method, points, inverse problem or None)
MEMORY_ROWS = [(m, n, None) for m in ("auto", "chebyshev", "fd-newton", "ivp") for n in (10**5, 10**6, 10**7)] + \
    [("auto", n, "B") for n in (10**5, 10**6, 10**7)] + [("auto", 10**6, "A")] + \
    [("auto", n, "C") for n in (10**6, 10**7)]

BENCH3D = {
    "bench3d-ns": ["--layer-solvers", "direct", "ldlt", "iterative"],
    "bench3d-film": ["--layer-solvers", "direct", "ldlt", "iterative", "--fluid-model", "lubrication",
                     "--ranks", "1", "2"],
}
LEVELS = ["coarse", "medium"]


def machine() -> dict:
    mem = None
    try:
        with open("/proc/meminfo") as f:
            mem = round(int(f.readline().split()[1]) / 2**20, 1)
    except (OSError, ValueError, IndexError):
        pass
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return dict(cpu=cpu, cores=os.cpu_count(), memory_gb=mem, system=f"{platform.system()} {platform.release()}",
                python=platform.python_version())


def _load():
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def _git_commit():
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
        return head + ("+changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return None


def _now():
    return datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat()


def _run_json(cmd) -> object:
    r = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True, check=True,
                       env=dict(os.environ, OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1")))
    return json.loads(r.stdout)


def measure_memory() -> list:
    sys.path.insert(0, str(ROOT))
    from ehd_reduced import memory
    rows = []
    for method, n, problem in MEMORY_ROWS:
        d = memory.measure(method, n, problem=problem)
        d.update(solver=method, problem=problem)
        print(f"memory: {d['method']} {n}: {d['measured'] / 1e6:.0f} MB", file=sys.stderr, flush=True)
        rows.append(d)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("record", choices=["reduced-bench", "memory", *BENCH3D])
    ap.add_argument("--levels", nargs="+", default=LEVELS, help="the 3D benches' levels (default: %(default)s)")
    ap.add_argument("--from", dest="from_file", default=None,
                    help="a 3D bench's JSON output already made by the record's command")
    ap.add_argument("--date", default=None, help="with --from: when that run started (UTC, ISO 8601)")
    ap.add_argument("--seconds", type=float, default=None, help="with --from: that run's wall time")
    ap.add_argument("--load", type=float, nargs=3, default=None, help="with --from: the load average before it")
    args = ap.parse_args(argv)
    name = args.record
    if name == "reduced-bench":
        cmd = [sys.executable, "-m", "ehd_reduced", "bench", "--json", "--plot", "docs/work_precision.png"]
    elif name == "memory":
        cmd = [sys.executable, "docs/records/record.py", "memory"]
    else:
        cmd = ["docker/run", "python3", "-m", "ehd3d", "bench", "--levels", *args.levels, *BENCH3D[name],
               "--out", f"results/{name}", "--json"]
    shown = " ".join(["python3", *cmd[1:]] if cmd[0] == sys.executable else cmd)
    load = args.load if args.from_file else _load()
    date = args.date if args.from_file else _now()
    t0 = time.perf_counter()
    if args.from_file:
        result = json.loads(Path(args.from_file).read_text())
        seconds = args.seconds
    else:
        result = measure_memory() if name == "memory" else _run_json(cmd)
        seconds = round(time.perf_counter() - t0, 1)
    record = dict(record=name, command=shown, date=date, seconds=seconds, machine=machine(),
                  load_before=load, load_after=None if args.from_file else _load(), git_commit=_git_commit(), result=result)
    out = HERE / f"{name}.json"
    out.write_text(json.dumps(record, indent=1) + "\n")
    print(f"record: wrote {out.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
