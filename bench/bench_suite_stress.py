"""The test suite run N times on a busy machine: finds the tests whose outcome depends on timing or load.

Each run is ``PYTHON -m pytest -q -rfE -p no:cacheprovider [PYTEST_ARGS]`` in the checkout, one after the other,
while every core is kept busy:

- ``--load busy`` (the default): one ``nice -n 0`` busy loop per core, started before the first run and stopped,
  by pid, after the last (or on Ctrl-C / SIGTERM);
- ``--load external``: the load is already there (say a study run at ``nice -n 0``); nothing is started, and
  ``--load-note`` says what it is. A one-minute load average below the core count at the start is reported.

The load average is sampled every 15 s during each run. One row per run (``bench/_results.make_row``, ``what``
``suite-under-load``) is appended to ``bench/data/suite-stress.jsonl`` (``--data``: another file, e.g. the
rows of a clean clone kept in the main checkout): params python, code (:func:`code_id`), load, load_note,
pytest_args, run, runs; figures rc, passed, failed, errors, skipped, wall_s, load_mean, load_min and the failing
tests' ids. Each run's pytest output goes to ``--log`` (``.cache/suite-stress/run-I.log``). The exit status is 1
when a run failed. :func:`report` renders the section "The suite under load" of bench/RESULTS.md: every run, the
runs that passed in a row per Python on the newest code, and the failures per test.

    .venv/bin/python bench/run.py suite-stress --runs 5                 # make test-stress N=5
    .venv/bin/python bench/run.py suite-stress --runs 2 --load external --load-note "e1-ppo study, 2 workers"
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _results import append_row, load_average, make_row, markdown_table, read_jsonl, stamp

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "bench" / "data" / "suite-stress.jsonl"
WHAT = "suite-under-load"
SECTION = "## The suite under load (bench/bench_suite_stress.py)"
LOADS = ("busy", "external")
SAMPLE_S = 15.0
"""Seconds between two samples of the load average during a run."""
CODE_EXCLUDES = (":!*.jsonl", ":!*.md")
"""What :func:`code_id` leaves out: data rows and pages, which a run of the suite reads but which change with every
measurement committed."""
COUNT_RE = re.compile(r"(\d+) (passed|failed|errors?|skipped|xfailed|xpassed|deselected)\b")
FAIL_RE = re.compile(r"^(FAILED|ERROR) (\S+)")


@contextmanager
def busy_load(n: int, python: str = sys.executable) -> Iterator[list[int]]:
    """``n`` busy loops at ``nice -n 0`` for the duration of the block; yields their pids and stops exactly those."""
    procs = [subprocess.Popen(["nice", "-n", "0", python, "-c", "while True: pass"], stdin=subprocess.DEVNULL)
             for _ in range(n)]
    try:
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


class LoadSampler:
    """The one-minute load average, sampled every ``every`` seconds on a thread while the block runs."""

    def __init__(self, every: float = SAMPLE_S) -> None:
        self.every = every
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while True:
            self.samples.append(load_average())
            if self._stop.wait(self.every):
                return

    def __enter__(self) -> LoadSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.samples.append(load_average())


def parse_output(text: str) -> dict:
    """Counts (passed, failed, errors, skipped) from pytest's last summary line, and the ids of the failing tests
    from its ``-rfE`` short summary, of a pytest ``-q`` output."""
    counts = {"passed": 0, "failed": 0, "errors": 0, "skipped": 0}
    summary = next((line for line in reversed(text.splitlines()) if COUNT_RE.search(line)), "")
    for n, kind in COUNT_RE.findall(summary):
        key = "errors" if kind.startswith("error") else kind
        if key in counts:
            counts[key] = int(n)
    failures = [m.group(2) for m in map(FAIL_RE.match, text.splitlines()) if m]
    return {**counts, "failures": list(dict.fromkeys(failures))}


def code_id(root: Path = ROOT) -> str:
    """An id of the code the suite runs: a hash of the checkout's tracked files (their git blob ids, rows and
    pages left out), ``+dirty`` when one of them differs from the commit; ``"unknown"`` outside git."""
    try:
        listing = subprocess.run(["git", "-C", str(root), "ls-files", "-s", "--", ".", *CODE_EXCLUDES],
                                 capture_output=True, text=True, check=True).stdout
        dirty = subprocess.run(["git", "-C", str(root), "diff", "--quiet", "HEAD", "--", ".",
                                *CODE_EXCLUDES]).returncode
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return hashlib.sha1(listing.encode()).hexdigest()[:12] + ("+dirty" if dirty else "")


def python_version(python: str) -> str:
    """``X.Y.Z`` of the interpreter ``python``."""
    out = subprocess.run([python, "-c", "import platform; print(platform.python_version())"], capture_output=True,
                         text=True, check=True)
    return out.stdout.strip()


def _stop_group(proc: subprocess.Popen) -> None:
    """SIGTERM to ``proc``'s process group, then (10 s later at most) SIGKILL to what is left of it."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    with suppress(subprocess.TimeoutExpired):
        proc.wait(10.0)
    with suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def run_once(python: str, pytest_args: list[str], log: Path) -> dict:
    """One pytest run, its output to ``log``; the figures of its row."""
    line = [python, "-m", "pytest", "-q", "-rfE", "-p", "no:cacheprovider", *pytest_args]
    t0 = time.monotonic()
    with LoadSampler() as sampler, log.open("w") as out:
        # its own session, so that stopping this script also stops what the tests started (by process group)
        proc = subprocess.Popen(line, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            rc = proc.wait()
        except BaseException:
            _stop_group(proc)
            raise
    wall = time.monotonic() - t0
    loads = [x for x in sampler.samples if x == x]
    return {"rc": rc, **parse_output(log.read_text(errors="replace")), "wall_s": round(wall, 1),
            "load_mean": round(sum(loads) / len(loads), 2) if loads else None,
            "load_min": round(min(loads), 2) if loads else None}


def stress(runs: int, load: str, python: str, pytest_args: list[str], data: Path, log_dir: Path,
           load_note: str = "") -> int:
    """``runs`` runs of the suite under ``load``; one row each to ``data``; how many failed."""
    log_dir.mkdir(parents=True, exist_ok=True)
    version = python_version(python)
    code = code_id()
    cores = os.cpu_count() or 1
    if load == "external" and load_average() < cores:
        print(f"[suite-stress] the one-minute load average is {load_average():.2f}, below the {cores} cores: "
              "the external load does not keep every core busy", flush=True)
    failed = 0
    with busy_load(cores if load == "busy" else 0, python):
        for i in range(1, runs + 1):
            print(f"[suite-stress] run {i}/{runs} on Python {version}, load {load}"
                  f"{f' ({load_note})' if load_note else ''}", flush=True)
            figures = run_once(python, pytest_args, log_dir / f"run-{i}.log")
            params = {"python": version, "code": code, "load": load, "load_note": load_note, "pytest_args": pytest_args,
                      "run": i, "runs": runs}
            append_row(data, make_row(WHAT, params, figures))
            failed += figures["rc"] != 0
            print(f"[suite-stress] run {i}: rc {figures['rc']}, {figures['passed']} passed, {figures['failed']} "
                  f"failed, {figures['errors']} errors, {figures['skipped']} skipped in {figures['wall_s'] / 60:.1f} "
                  f"min, load {figures['load_mean']} (min {figures['load_min']})", flush=True)
            for test in figures["failures"]:
                print(f"[run {i}] FAILED {test}", flush=True)
    print(f"[suite-stress] {failed} of {runs} runs failed; rows in {data}", flush=True)
    return failed


def streaks(rows: list[dict]) -> dict[str, int]:
    """Per Python version: how many runs of the newest code it was run on (:func:`code_id`) passed in a row,
    counted back from its last run (a failed run ends the count)."""
    out: dict[str, int] = {}
    by_python: dict[str, list[dict]] = {}
    for row in rows:
        by_python.setdefault(row["params"]["python"], []).append(row)
    for version, own in by_python.items():
        newest = own[-1]["params"]["code"]
        n = 0
        for row in reversed(own):
            if row["params"]["code"] != newest or row["figures"]["rc"] != 0:
                break
            n += 1
        out[version] = n
    return out


def report(path: Path = DATA) -> str:
    """The section body: every run, the passing streak per Python, the failures per test."""
    rows = [r for r in read_jsonl(path) if r.get("what") == WHAT]
    if not rows:
        return f"No rows yet in `bench/data/{path.name}` (`python bench/run.py suite-stress`)."
    body = []
    for r in rows:
        p, f = r["params"], r["figures"]
        load = "busy loops" if p["load"] == "busy" else f"external: {p['load_note'] or 'not named'}"
        body.append([str(r["time"])[:16].replace("T", " "), r["commit"], p["code"], p["python"], load,
                     f"{f['load_mean']} (min {f['load_min']})", f"{f['wall_s'] / 60:.1f}",
                     f"{f['passed']} / {f['failed'] + f['errors']} / {f['skipped']}",
                     ", ".join(f"`{t}`" for t in f["failures"]) or "none"])
    parts = [
        "The whole suite (`pytest -q`, or the arguments named) run several times while every core is busy, one row "
        "per run: a test whose outcome depends on the machine's load fails here. `make test-stress N=5` keeps "
        "the cores busy with one busy loop each; `--load external` runs beside a load that is already there (a "
        "study at `nice -n 0`). The load is the one-minute load average sampled every 15 s during the run.",
        "",
        markdown_table(["date (UTC)", "commit", "code", "Python", "load", "load mean", "minutes",
                        "passed / failed / skipped", "failures"], body),
        "",
        "Runs passed in a row on the newest code each Python was run on (`code`: a hash of the tracked files, data "
        "rows and pages left out, so committing a measurement keeps it), counted back from its last run: "
        + "; ".join(f"{v}: {n}" for v, n in sorted(streaks(rows).items())) + ".",
    ]
    tally = Counter(t for r in rows for t in r["figures"]["failures"])
    if tally:
        parts += ["", "Failures per test, over all the runs above: "
                  + "; ".join(f"`{t}` {n}" for t, n in tally.most_common()) + "."]
    parts += ["", f"Machine of the newest row: {stamp(rows[-1])}."]
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench/run.py suite-stress", description=__doc__.split("\n\n")[0],
                                 epilog="Arguments after -- go to pytest (default: the whole suite).")
    ap.add_argument("--runs", type=int, default=5, help="how many runs of the suite, one after the other")
    ap.add_argument("--load", choices=LOADS, default="busy",
                    help="busy: one busy loop per core, started and stopped here; external: a load already there")
    ap.add_argument("--load-note", default="", help="what the external load is (recorded in each row)")
    ap.add_argument("--python", default=sys.executable, help="the interpreter that runs pytest (default: this one)")
    ap.add_argument("--data", type=Path, default=DATA, help="the rows file (default: bench/data/suite-stress.jsonl)")
    ap.add_argument("--log", type=Path, default=ROOT / ".cache" / "suite-stress",
                    help="folder for each run's pytest output")
    argv = sys.argv[1:] if argv is None else argv
    pytest_args: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, pytest_args = argv[:cut], argv[cut + 1:]
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error(f"--runs must be at least 1, not {args.runs}")
    if args.load == "busy" and args.load_note:
        ap.error("--load-note names an external load; with --load busy the load is this script's busy loops")

    def _stop(signum: int, _frame: object) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _stop)
    return 1 if stress(args.runs, args.load, args.python, pytest_args, args.data, args.log, args.load_note) else 0


if __name__ == "__main__":
    sys.exit(main())
