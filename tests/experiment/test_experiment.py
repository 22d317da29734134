"""Experiment suites: the grid, skip/resume, tables, dry-run, shared workers (pool and real local Ray)."""

import csv
import io
import os
import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from autorobotist.cli.main import main
from autorobotist.evaluation import InlineExecutor, evaluate
from autorobotist.evaluation.shared import ExecutorClosedError, SharedExecutor
from autorobotist.evaluation.simulator import simulator_build
from autorobotist.experiment import (
    ExperimentError,
    ExperimentSpec,
    find_config,
    plan_experiment,
    run_experiment,
    write_summary,
)
from autorobotist.experiment.plan import upsample_function
from autorobotist.experiment.scheduler import RunTask, run_tasks
from autorobotist.report.metrics import compare_seeds, summarise
from autorobotist.run.runner import start_run
from autorobotist.store import RunStore
from autorobotist.store.run import EvalRecord

TINY = {
    "name": "tiny",
    "protocol": "debug",
    "params": {"delay_s": 0.002},
    "seeds": 2,
    "budgets": 30,
    "tasks": ["Walker-v0", "Carrier-v0"],
    "sizes": [5],
    "variants": [{"name": "ga", "method": "ga"}, {"name": "auto", "method": "auto", "options": {"llm": "offline"}}],
    "table": "table1",
}


def spec_of(**over) -> ExperimentSpec:
    return ExperimentSpec.from_dict({**TINY, **over})


def run_evals(path: Path) -> list[tuple[int, str, float | None]]:
    with RunStore.open(path) as s:
        return [(r.eval_index, r.body_hash, r.fitness) for r in s.evaluations()]


def quiet(msg: str) -> None:
    pass


@pytest.fixture(scope="module")
def pool_experiment(tmp_path_factory):
    """The tiny experiment (2 tasks × {ga, auto offline} × 2 seeds, budget 30) on a 2-worker pool."""
    out = tmp_path_factory.mktemp("exp") / "tiny"
    res = run_experiment(spec_of(), out, executor="pool", workers=2, log=quiet, heartbeat_s=None)
    return out, res


# ------------------------------------------------------------------------------------------------ grid
def test_tiny_experiment_on_the_pool(pool_experiment):
    out, res = pool_experiment
    assert res.ok and len(res.plan) == 8
    names = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert names == sorted(f"{t}-5x5-{v}-s{s}" for t in ("Walker-v0", "Carrier-v0") for v in ("ga", "auto")
                           for s in (0, 1))
    for n in names:
        with RunStore.open(out / n) as st:
            assert st.status == "finished" and st.n_evaluations() == 30
            assert st.config["options"].get("llm", "offline") == "offline"
    assert {o.status for o in res.outcomes.values()} == {"done"}
    assert res.utilisation is not None and res.utilisation["jobs"] > 0
    for f in ("table1.md", "table1.csv", "runs.csv", "config.yaml", "experiment.json", "state.json"):
        assert (out / f).exists(), f
    md = (out / "table1.md").read_text()
    assert "| Task | GA | Auto-Robotist | Δ | S | L |" in md
    assert "protocol `debug`: instant pseudo-fitness" in md and "NOT a fitness" in md  # what made the numbers
    assert re.search(r"\| Walker \| \S+ ± \S+ \|", md)


def test_second_invocation_evaluates_nothing_new(pool_experiment):
    out, _ = pool_experiment
    before = {p.name: run_evals(p) for p in out.iterdir() if p.is_dir()}
    res = run_experiment(spec_of(), out, executor="pool", workers=2, log=quiet, heartbeat_s=None)
    assert res.ok and res.outcomes == {} and res.utilisation is None
    assert {p.name: run_evals(p) for p in out.iterdir() if p.is_dir()} == before


def test_interrupted_run_is_resumed_exactly(pool_experiment, tmp_path):
    ref_out, _ = pool_experiment
    spec = spec_of()
    out = tmp_path / "tiny"
    plan = {p.key: p for p in plan_experiment(spec, out)}
    victim = plan["Walker-v0-5x5-auto-s1"]

    class Interrupt(Exception):
        pass

    class StopAfter(InlineExecutor):
        def __init__(self, n):
            self.n = n

        def run(self, jobs):
            for i, r in super().run(jobs):
                if self.n == 0:
                    raise Interrupt
                self.n -= 1
                yield i, r

    with pytest.raises(Interrupt):
        start_run(victim.config, victim.path, executor=StopAfter(27), progress=False)
    assert len(run_evals(victim.path)) == 27
    assert {p.key: p.state for p in plan_experiment(spec, out)}[victim.key] == "resume"
    lines = []  # resumed on in-process threads, compared with the uninterrupted pool runs
    res = run_experiment(spec, out, executor="inline", workers=2, log=lines.append, heartbeat_s=None)
    assert res.ok
    assert any("resume 27/30" in ln for ln in lines)
    for key in plan:
        assert run_evals(out / key) == run_evals(ref_out / key), key
    assert (out / "table1.md").read_text().replace(str(out), "") == \
        (ref_out / "table1.md").read_text().replace(str(ref_out), "")


def test_changed_config_is_refused(pool_experiment):
    out, _ = pool_experiment
    with pytest.raises(ExperimentError, match=r"another configuration \(budget: stored 30, planned 40\)"):
        plan_experiment(spec_of(budgets=40), out)


def test_local_ray_runtime_gives_the_same_experiment(pool_experiment, tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    ref_out, _ = pool_experiment
    monkeypatch.setenv("RAY_worker_niceness", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        out = tmp_path / "tiny-ray"
        res = run_experiment(spec_of(), out, executor="ray", workers=2, log=quiet, heartbeat_s=None,
                             timeout_s=60)
        assert res.ok and res.utilisation["slots"] == 2
        for p in res.plan:
            assert run_evals(out / p.key) == run_evals(ref_out / p.key), p.key
        assert (out / "table1.csv").read_text() == (ref_out / "table1.csv").read_text()
    finally:
        ray.shutdown()


def test_transfer_dependencies_and_upsample_variants(tmp_path):
    spec = ExperimentSpec.from_dict({
        "name": "deps", "protocol": "debug", "seeds": [3], "budgets": {5: 30, 10: 30}, "tasks": ["Walker-v0"],
        "variants": [
            {"name": "ga", "method": "ga", "sizes": [5, 10]},
            {"name": "auto", "method": "auto", "sizes": [5], "options": {"llm": "offline"}},
            {"name": "auto-ref", "method": "auto", "sizes": [10],
             "options": {"llm": "offline", "import_library_from": "auto", "reference": True}},
            {"name": "up-ga", "kind": "upsample", "source": "ga"},
        ],
        "table": "table2",
    })
    out = tmp_path / "deps"
    plan = plan_experiment(spec, out)
    keys = [p.key for p in plan]
    assert keys.index("Walker-v0-5x5-auto-s3") < keys.index("Walker-v0-10x10-auto-ref-s3")
    dep = {p.key: p for p in plan}["Walker-v0-10x10-auto-ref-s3"]
    assert dep.source_key == "Walker-v0-5x5-auto-s3"
    source = os.path.abspath(out / "Walker-v0-5x5-auto-s3")
    assert dep.config.options == {"llm": "offline", "reference": True, "import_library": source}
    res = run_experiment(spec, out, executor="inline", workers=2, log=quiet, heartbeat_s=None, parallel_runs=4)
    with RunStore.open(out / "Walker-v0-5x5-auto-s3") as src, RunStore.open(dep.path) as dst:
        assert float(src.meta("finished")) <= float(dst.meta("created"))
        assert dst.config["options"]["import_library"] == source
        assert dst.meta("llm_backend") == "offline"
    assert upsample_function() is not None
    assert res.ok and {o.status for o in res.outcomes.values()} == {"done"}
    with RunStore.open(out / "Walker-v0-10x10-up-ga-s3") as up, RunStore.open(out / "Walker-v0-5x5-ga-s3") as ga5:
        assert up.status == "finished" and up.config["size"] == 10 and up.n_evaluations() == 1
        assert up.config["options"]["source_elites"][0]["hash"] == ga5.best().body_hash
    md = (out / "table2.md").read_text()
    row = next(x for x in md.splitlines() if x.startswith("| Walker |"))
    cells = [c.strip() for c in row.strip("|").split("|")][1:]
    assert cells[0] != "—" and cells[2] != "—" and cells[4] != "—" and cells[1] == "—"  # no up-auto variant
    # a second invocation finds everything finished, the upsample step included
    assert run_experiment(spec, out, executor="inline", log=quiet, heartbeat_s=None).outcomes == {}


def test_source_experiment_runs_are_reused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    common = {"protocol": "debug", "seeds": [0], "tasks": ["Balancer-v0"]}
    first = ExperimentSpec.from_dict({**common, "name": "one", "budgets": 25, "table": "table1",
                                      "variants": [{"name": "ga", "method": "ga"},
                                                   {"name": "auto", "method": "auto", "options": {"llm": "offline"}}]})
    assert run_experiment(first, None, executor="inline", log=quiet, heartbeat_s=None).ok
    assert (tmp_path / "experiments" / "one" / "Balancer-v0-5x5-auto-s0" / "run.sqlite").exists()
    second = ExperimentSpec.from_dict({
        **common, "name": "two", "budgets": {5: 25, 10: 25}, "source_experiment": "experiments/one",
        "table": "table2",
        "variants": [{"name": "ga", "method": "ga", "sizes": [5, 10]},
                     {"name": "auto", "method": "auto", "sizes": [5], "options": {"llm": "offline"}},
                     {"name": "auto-ref", "method": "auto", "sizes": [10],
                      "options": {"llm": "offline", "import_library_from": "auto"}},
                     {"name": "up-auto", "kind": "upsample", "source": "auto"}]})
    plan = {p.key: p for p in plan_experiment(second, Path("experiments/two"))}
    assert plan["Balancer-v0-5x5-auto-s0"].external and plan["Balancer-v0-5x5-auto-s0"].state == "done"
    res = run_experiment(second, None, executor="inline", workers=2, log=quiet, heartbeat_s=None)
    assert res.ok and sorted(res.outcomes) == ["Balancer-v0-10x10-auto-ref-s0", "Balancer-v0-10x10-ga-s0",
                                               "Balancer-v0-10x10-up-auto-s0"]
    two = tmp_path / "experiments" / "two"
    assert not (two / "Balancer-v0-5x5-auto-s0").exists()
    with RunStore.open(two / "Balancer-v0-10x10-auto-ref-s0") as s:
        src = tmp_path / "experiments" / "one" / "Balancer-v0-5x5-auto-s0"
        assert s.config["options"]["import_library"] == str(src)
    # a source run with another configuration is not reused
    other = ExperimentSpec.from_dict({**common, "name": "three", "budgets": 50, "source_experiment": "experiments/one",
                                      "variants": [{"name": "ga", "method": "ga"}]})
    assert not plan_experiment(other, Path("experiments/three"))[0].external


# ------------------------------------------------------------------------------------------------ tables
def make_run(path: Path, cfg: dict, fitness: list, status: str = "finished") -> None:
    with RunStore.create(path, cfg) as s:
        for i, f in enumerate(fitness):
            s.write_evaluation(EvalRecord(i, i // 5, i % 5, [[1]], f"h{i}", None, "init", {}, f,
                                          None if f is not None else "boom", "debug", {}, cfg["seed"], 0.0, False,
                                          {}))
        s.set_meta("status", status)


def curve_for(rng, n, scale):
    return [float(x) for x in rng.normal(scale, 1.0, n)]


def test_table_captions_say_what_produced_the_numbers():
    from autorobotist.experiment.tables import protocol_label

    assert "(not PPO)" in protocol_label("open-loop", {})
    short = protocol_label("ppo-short", {"total_timesteps": 25_600})
    assert "not the paper's budget" in short and "changed from its defaults: total_timesteps=25600" in short
    assert "changed" not in protocol_label("paper", {}) and "512,512 steps" in protocol_label("paper", {})


def test_table1_writer_on_constructed_runs(tmp_path):
    spec = spec_of(seeds=3, budgets=10)
    out = tmp_path / "t1"
    plan = plan_experiment(spec, out)
    rng = np.random.default_rng(0)
    fits = {}
    for p in plan:
        f = curve_for(rng, 10, 3.0 if p.variant.name == "auto" else 2.0)
        if p.key == "Carrier-v0-5x5-ga-s2":
            f[3] = None  # a failed evaluation: counts against the budget, never fitness 0
        fits[p.key] = f
        if p.key == "Carrier-v0-5x5-auto-s2":
            make_run(p.path, p.config.to_dict(), f[:6], status="running")  # unfinished: left out
        else:
            make_run(p.path, p.config.to_dict(), f)
    table, written = write_summary(spec, plan_experiment(spec, out), out)
    md = (out / "table1.md").read_text()
    rows = list(csv.DictReader(io.StringIO((out / "table1.csv").read_text())))
    assert [r["task"] for r in rows] == ["Walker-v0", "Carrier-v0"]
    # Walker: all three seeds of both methods
    ga = [fits[f"Walker-v0-5x5-ga-s{s}"] for s in range(3)]
    au = [fits[f"Walker-v0-5x5-auto-s{s}"] for s in range(3)]
    want = compare_seeds(list(zip(au, ga, strict=True)))
    w = rows[0]
    assert float(w["ga"]) == pytest.approx(summarise([max(x) for x in ga]).mean, abs=1e-6)
    assert float(w["auto_robotist"]) == pytest.approx(want["max_fitness_a"].mean, abs=1e-6)
    for key in ("delta", "S", "L"):
        assert float(w[key]) == pytest.approx(want[key].mean, abs=1e-6)
        assert float(w[f"{key}_ci_low"]) == pytest.approx(want[key].ci_low, abs=1e-6)
        assert float(w[f"{key}_ci_high"]) == pytest.approx(want[key].ci_high, abs=1e-6)
        assert w[f"{key}_n"] == "3"
    half = (want["delta"].ci_high - want["delta"].ci_low) / 2
    delta_txt = f"{want['delta'].mean:+.2f} ± {half:.2f}"
    assert f"| {delta_txt} |" in md
    walker_line = next(line for line in md.splitlines() if line.startswith("| Walker |"))
    cells = [c.strip() for c in walker_line.strip("|").split("|")]
    assert len(cells) == 6 and all(re.fullmatch(r"\*{0,2}[+-]?\d+\.\d\d ± \d+\.\d\d\*{0,2}", c) for c in cells[1:])
    assert sum(c.startswith("**") for c in cells[1:3]) == 1  # the better method is bold
    # Carrier: auto seed 2 unfinished -> 2 pairs; ga's failed evaluation is not a zero
    c = rows[1]
    assert c["auto_robotist_n"] == "2" and c["ga_n"] == "3" and c["delta_n"] == "2"
    assert "Carrier 5×5: auto seed 2 is running (6/10 evaluations); left out" in md
    ga_c = [fits[f"Carrier-v0-5x5-ga-s{s}"] for s in range(3)]
    assert float(c["ga"]) == pytest.approx(np.mean([max(x for x in f if x is not None) for f in ga_c]), abs=1e-6)
    assert table is not None and [p.name for p in written] == ["runs.csv", "table1.md", "table1.csv"]


def test_single_seed_cells_have_no_interval(tmp_path):
    spec = spec_of(seeds=[0], budgets=5, tasks=["Walker-v0"])
    out = tmp_path / "one"
    for p in plan_experiment(spec, out):
        f = [1.0, 2.0, 2.0, 2.5, 2.5] if p.variant.name == "ga" else [2.0, 2.6, 2.6, 2.6, 2.6]
        make_run(p.path, p.config.to_dict(), f)
    write_summary(spec, plan_experiment(spec, out), out)
    md = (out / "table1.md").read_text()
    # GA endpoint 2.5 reached by auto at e=2, by GA at e=4: S = 2; auto strictly ahead at every e: L = 1
    assert "| Walker | 2.50 | **2.60** | +0.10 | 2.00 | 1.00 |" in md
    row = next(csv.DictReader(io.StringIO((out / "table1.csv").read_text())))
    assert row["S"] == "2.0" and row["S_n"] == "1" and row["L"] == "1.0"


def test_table2_and_variants_writers(tmp_path):
    spec = ExperimentSpec.from_dict({
        "name": "t2", "protocol": "debug", "seeds": [0, 1], "budgets": 5, "tasks": ["Pusher-v0"],
        "variants": [
            {"name": "ga", "method": "ga", "sizes": [5, 10]},
            {"name": "auto", "method": "auto", "sizes": [5]},
            {"name": "auto-noref", "method": "auto", "sizes": [10], "options": {"import_library_from": "auto"}},
            {"name": "auto-ref", "method": "auto", "sizes": [10],
             "options": {"import_library_from": "auto", "reference": True}},
            {"name": "up-ga", "kind": "upsample", "source": "ga"},
            {"name": "up-auto", "kind": "upsample", "source": "auto"},
        ],
        "table": "table2",
    })
    out = tmp_path / "t2"
    value = {"ga": 1.0, "auto": 1.5, "auto-noref": 2.0, "auto-ref": 3.0, "up-ga": -1.0, "up-auto": 0.5}
    for p in plan_experiment(spec, out):
        base = value[p.variant.name] + 0.1 * p.seed + (0.2 if p.size == 10 and p.variant.name == "ga" else 0.0)
        cfg = p.config.to_dict() if p.config else {"seed": p.seed, "budget": 1}
        make_run(p.path, cfg, [base - 0.5] * 2 + [base] * 3 if p.config else [base])
    write_summary(spec, plan_experiment(spec, out), out)
    md = (out / "table2.md").read_text()
    assert ("| Task | Upsampling GA | Upsampling Auto-Robotist | Full search GA | Auto-Robotist w/o ref | "
            "Auto-Robotist w/ ref | Δ | S | L |") in md
    line = next(x for x in md.splitlines() if x.startswith("| Pusher |"))
    cells = [c.strip() for c in line.strip("|").split("|")][1:]
    assert cells[0].startswith("-0.95 ± ") and cells[1].startswith("0.55 ± ")
    assert cells[2].startswith("1.25 ± ") and cells[3].startswith("2.05 ± ")
    assert cells[4].startswith("**3.05 ± ") and cells[5] == "+1.80 ± 0.00"
    row = next(csv.DictReader(io.StringIO((out / "table2.csv").read_text())))
    assert float(row["delta"]) == pytest.approx(1.8) and float(row["L"]) == pytest.approx(1.0)

    abl = ExperimentSpec.from_dict({
        "name": "abl", "protocol": "debug", "seeds": [0], "budgets": 5, "tasks": ["Pusher-v0"],
        "variants": [{"name": "full", "method": "auto"}, {"name": "a1", "method": "auto", "label": "A1 no Diagnose",
                                                          "options": {"no_diagnose": True}}],
        "table": {"kind": "variants", "reference": "full"},
    })
    out2 = tmp_path / "abl"
    for p in plan_experiment(abl, out2):
        make_run(p.path, p.config.to_dict(), [8.0] * 5 if p.variant.name == "full" else [6.0] * 5)
    write_summary(abl, plan_experiment(abl, out2), out2)
    md2 = (out2 / "variants.md").read_text()
    assert "| Pusher 5×5 | A1 no Diagnose | 6.00 | -25.0% |" in md2
    assert "| Pusher 5×5 | full | 8.00 | — |" in md2


# ------------------------------------------------------------------------------------------------ CLI
def test_dry_run_prints_grid_evaluations_and_cost(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("AUTOROBOTIST_SIMULATOR", "stock")  # the reference speeds, unscaled
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text("name: tiny\nprotocol: open-loop\nseeds: 2\nbudgets: 30\ntasks: [Walker-v0, Carrier-v0]\n"
                   "variants:\n  - {name: ga, method: ga}\n  - {name: auto, method: auto, options: {llm: offline}}\n"
                   "table: table1\n")
    assert main(["experiment", str(cfg), "--dry-run", "--out", str(tmp_path / "x"), "--workers", "2"]) == 0
    text = capsys.readouterr().out
    assert "Walker-v0-5x5-ga-s0" in text and "Carrier-v0-5x5-auto-s1" in text
    assert "runs: 8 (8 to start, 0 to resume, 0 finished)" in text
    assert "evaluations: 240 in all, 240 to do" in text
    assert re.search(r"Walker-v0 5x5\s+11\.3 s", text)  # 6,750 env steps at 598 steps/s
    assert re.search(r"estimated cost: 0\.\d core-hours in all", text)
    assert "2 workers ≈" in text
    assert not (tmp_path / "x").exists()  # a dry run writes nothing


def test_shipped_configs_by_bare_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("AUTOROBOTIST_SIMULATOR", "patched")  # the default once scripts/setup.sh ran
    assert find_config("paper-table1").name == "paper-table1.yaml"
    assert main(["experiment", "paper-table1.yaml", "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "evaluations: 10,500 in all" in text and "Pusher-v0-5x5-auto-s0" in text
    assert re.search(r"estimated cost: [\d,]+\.\d core-hours", text)
    monkeypatch.setenv("AUTOROBOTIST_SIMULATOR", "stock")
    assert main(["experiment", "paper-table1.yaml", "--dry-run"]) == 0
    stock = capsys.readouterr().out
    assert re.search(r"estimated cost: [\d,]+\.\d core-hours", stock)  # the stock simulator: more (below)
    assert "(stock simulator)" in stock and "(patched simulator)" in text
    hours = {name: float(re.search(r"estimated cost: ([\d,.]+) core-hours", s).group(1).replace(",", ""))
             for name, s in (("patched", text), ("stock", stock))}
    assert hours["patched"] < hours["stock"]
    monkeypatch.delenv("AUTOROBOTIST_SIMULATOR")  # unset: the build installed
    assert main(["experiment", "paper-table1.yaml", "--dry-run"]) == 0
    label = "stock" if simulator_build() == "stock" else "patched"
    assert f"({label} simulator)" in capsys.readouterr().out
    for name in ("paper-table2", "quick-table2", "ablations-pusher"):
        assert main(["experiment", name, "--dry-run"]) == 0
    texts = capsys.readouterr().out
    assert "Walker-v0-10x10-auto-ref-s0" in texts and "Pusher-v0-5x5-a3-pure-llm-s0" in texts
    for name in ("quick-table1", "quick-table2"):  # the quick configs fit an hour on 2 cores
        main(["experiment", name, "--dry-run", "--workers", "2"])
        m = re.search(r"2 workers ≈ ([\d.]+) min", capsys.readouterr().out)
        assert m and float(m.group(1)) < 50, name
    assert main(["experiment", "no-such-config", "--dry-run"]) == 2
    assert "shipped: ablations-pusher.yaml" in capsys.readouterr().err


def test_cli_experiment_runs_and_reports(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("name: c\nprotocol: debug\nseeds: 1\nbudgets: 25\ntasks: [Jumper]\n"
                   "variants: [{name: ga, method: ga}, {name: auto, method: auto, options: {llm: offline}}]\n"
                   "table: table1\n")
    out = tmp_path / "c"
    assert main(["experiment", str(cfg), "--out", str(out), "--executor", "inline", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "| Jumper |" in text and "wrote " in text
    assert main(["experiment", str(cfg), "--out", str(out), "--tables-only"]) == 0
    assert main(["experiment", str(cfg), "--out", str(out), "--workers", "0"]) == 2


@pytest.mark.parametrize("bad, msg", [
    ({"colour": "red"}, "unknown experiment key"),
    ({"variants": [{"name": "ga", "method": "ga", "options": {"no_diagnose": True}}]}, "unknown ga option"),
    ({"variants": [{"name": "a", "method": "auto", "options": {"no_diagnos": True}}]}, "unknown auto option"),
    ({"variants": [{"name": "g", "method": "ga"},
                   {"name": "t", "method": "auto", "sizes": [10], "options": {"import_library_from": "g"}}]},
     "must be an auto variant"),
    ({"variants": [{"name": "a", "method": "auto", "sizes": [10]},
                   {"name": "u", "kind": "upsample", "source": "a"}]}, "has no 5x5 runs"),
    ({"variants": [{"name": "g", "method": "ga"}, {"name": "g", "method": "ga"}]}, "unique"),
    ({"seeds": 0}, "seeds"),
    ({"budgets": {"Walkr": 3}}, "neither a task"),
    ({"protocol": "nope"}, "unknown protocol"),
    ({"table": {"kind": "table1", "ga": "nope"}}, "table.ga 'nope'"),
    ({"keep_policies": "best-3"}, r"keep_policies must be 'none', 'all' or 'top-K' .*got 'best-3'"),
    ({"keep_policies": "top-0"}, "keep_policies must be"),
    ({"keep_policies": 5}, r"keep_policies must be .*got 5"),
])
def test_spec_validation(bad, msg):
    with pytest.raises(ExperimentError, match=msg):
        spec_of(**bad)


def test_budget_resolution():
    s = spec_of(budgets={"scale": 0.2, 10: 40, "Pusher": {5: 99}})
    assert s.budget("Walker-v0", 5) == 50 and s.budget("Jumper-v0", 5) == 150
    assert s.budget("Walker-v0", 10) == 40 and s.budget("Pusher-v0", 5) == 99 and s.budget("Pusher-v0", 10) == 40
    p = spec_of(budgets="paper")
    assert [p.budget(t, 5) for t in ("Walker-v0", "Balancer-v0", "Pusher-v0")] == [250, 500, 750]
    assert p.budget("Carrier-v0", 10) == 1000


# ------------------------------------------------------------------------------------------------ multi


def test_shared_pool_isolates_crashes_between_runs(debug_jobs):
    good = debug_jobs(6, seed=1, delay_s=0.05)
    bad = debug_jobs(2, seed=2, fail="segfault") + debug_jobs(1, seed=3, fail="raise")
    out = {}
    with SharedExecutor.create("pool", workers=2) as shared:
        def drive(name, js):
            out[name] = evaluate(js, shared.executor(name))

        ts = [threading.Thread(target=drive, args=("good", good)), threading.Thread(target=drive, args=("bad", bad))]
        for t in ts:
            t.start()
        for t in ts:
            t.join(120)
        u = shared.utilisation()
    assert [r.fitness for r in out["good"]] == [r.fitness for r in evaluate(good, InlineExecutor())]
    assert [r.ok for r in out["bad"]] == [False, False, False]
    assert "SIGSEGV" in out["bad"][0].error and "requested failure" in out["bad"][2].error
    assert u["jobs"] == 9 and u["slots"] == 2 and shared.stats.per_label == {"good": 6, "bad": 3}


def test_run_tasks_dependencies_failures_and_parallel_limit():
    order, live, peak = [], [0], [0]
    lock = threading.Lock()

    def work(name, fail=False):
        def fn(ex):
            with lock:
                live[0] += 1
                peak[0] = max(peak[0], live[0])
                order.append(name)
            time.sleep(0.05)
            with lock:
                live[0] -= 1
            if fail:
                raise RuntimeError(f"{name} broke")
            return name
        return fn

    tasks = [RunTask("a", work("a")), RunTask("b", work("b", fail=True)), RunTask("c", work("c"), ("a",)),
             RunTask("d", work("d"), ("b",)), RunTask("e", work("e"), ("d",)), RunTask("f", work("f"), ("zz",))]
    with SharedExecutor.create("inline", workers=1) as shared:
        res = run_tasks(tasks, shared, parallel=2)
    assert {k: o.status for k, o in res.items()} == {"a": "done", "b": "failed", "c": "done", "d": "blocked",
                                                    "e": "blocked", "f": "done"}
    assert "b broke" in res["b"].error and "b failed" in res["d"].error
    assert order.index("c") > order.index("a") and peak[0] <= 2


def test_interrupt_aborts_waiting_runs(debug_jobs):
    slow = debug_jobs(4, seed=5, delay_s=0.3)
    shared = SharedExecutor.create("inline", workers=1)
    seen = []

    def fn(ex):
        return evaluate(slow, ex)

    def hook(event, key, outcome):
        seen.append((event, key))
        if event == "start" and key == "b":
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tasks([RunTask("a", fn), RunTask("b", fn)], shared, parallel=2, on_event=hook)
    assert shared.closed
    with pytest.raises(ExecutorClosedError):
        list(shared.executor("late").run(slow))


def test_an_executor_failure_stops_the_runs_instead_of_failing_every_evaluation(debug_jobs):
    class Broken(InlineExecutor):
        def run(self, jobs):
            raise OSError("cluster unreachable")
            yield  # pragma: no cover

    for warm_up in (False, True):  # failing in the warm-up or in a job
        shared = SharedExecutor(2, make_slot=Broken, warm_up=warm_up)
        res = run_tasks([RunTask("a", lambda ex: evaluate(debug_jobs(3), ex))], shared, parallel=1)
        assert res["a"].status == "interrupted" and "cluster unreachable" in res["a"].error
        assert shared.closed and "OSError: cluster unreachable" in shared.failure


def test_prompts_and_on_llm_failure_keys_reach_every_auto_run(tmp_path):
    """Issue 12: top-level ``prompts`` (checked when the spec is read) and ``on_llm_failure``."""
    d = tmp_path / "prompts"
    d.mkdir()
    (d / "merge.txt").write_text("Duplicates?\n{skills_full_content}\n")
    base = {"name": "p", "protocol": "debug", "tasks": ["Walker-v0"], "budgets": 50,
            "variants": [{"name": "auto", "method": "auto", "options": {"llm": "offline"}},
                         {"name": "ga", "method": "ga"}]}
    spec = ExperimentSpec.from_dict({**base, "prompts": str(d), "on_llm_failure": "stop"})
    plan = {p.variant.name: p for p in plan_experiment(spec, tmp_path / "out")}
    opts = plan["auto"].config.options
    assert opts["prompts"] == os.path.abspath(d) and opts["on_llm_failure"] == "stop"
    assert "prompts" not in plan["ga"].config.options
    (d / "merge.txt").write_text("Duplicates of {skill_names}?\n")
    with pytest.raises(ExperimentError, match=r"prompts: .*merge\.txt.*skill_names"):
        ExperimentSpec.from_dict({**base, "prompts": str(d)})
    with pytest.raises(ExperimentError, match="on_llm_failure"):
        ExperimentSpec.from_dict({**base, "on_llm_failure": "retry"})


def test_keep_policies_key_keeps_the_trained_controllers_of_every_run(tmp_path):
    """Issue 10: ``keep_policies`` (as ``run --keep-policies``) reaches every run, started or resumed.

    Tiny PPO (ppo-short, 1024 steps): seed 0 is started by the experiment; seed 1 was started without
    the key and interrupted after one evaluation, so only the evaluations after its resume have files;
    the upsample steps (10x10) keep theirs too.
    """
    base = {"name": "pol", "protocol": "ppo-short", "params": {"total_timesteps": 1024, "eval_interval": 1},
            "seeds": [0, 1], "budgets": 2, "pop_size": 2, "tasks": ["Walker-v0"],
            "variants": [{"name": "ga", "method": "ga"}, {"name": "up", "kind": "upsample", "source": "ga"}]}
    assert spec_of().keep_policies == "none"
    spec = ExperimentSpec.from_dict({**base, "keep_policies": "All"})
    assert spec.keep_policies == "all" and spec.to_dict()["keep_policies"] == "all"
    out = tmp_path / "pol"
    plan = {p.key: p for p in plan_experiment(spec, out)}
    assert {p.keep_policies for p in plan.values()} == {"all"}
    assert "keep_policies" not in plan["Walker-v0-5x5-ga-s0"].config.options  # not part of the run's identity

    class Interrupt(Exception):
        pass

    class StopAfter(InlineExecutor):
        def run(self, jobs):
            for n, (i, r) in enumerate(super().run(jobs)):
                if n == 1:
                    raise Interrupt
                yield i, r

    late = plan["Walker-v0-5x5-ga-s1"]
    with pytest.raises(Interrupt):
        start_run(late.config, late.path, executor=StopAfter(), progress=False)
    assert len(run_evals(late.path)) == 1
    res = run_experiment(spec, out, executor="inline", workers=1, log=quiet, heartbeat_s=None)
    assert res.ok
    for key, first in (("Walker-v0-5x5-ga-s0", 0), ("Walker-v0-5x5-ga-s1", 1), ("Walker-v0-10x10-up-s0", 0)):
        with RunStore.open(out / key) as st:
            assert st.n_evaluations() == (1 if "-up-" in key else 2) and st.meta("keep_policies") == "all"
            kept = {r.body_hash for r in st.evaluations() if r.eval_index >= first and r.error is None}
        assert kept and sorted(f.stem for f in (out / key / "policies").glob("*.npz")) == sorted(kept), key
    # an output option: the same folders planned without it are finished runs, not "another configuration"
    assert [p.state for p in plan_experiment(ExperimentSpec.from_dict(base), out)] == ["done"] * 4


def test_ray_s_own_messages_go_to_the_experiment_folder(tmp_path, monkeypatch):
    """The ray executor of an experiment is given ``<out>/ray.log`` for Ray's own messages (an explicit option wins)."""
    from autorobotist.evaluation import shared

    seen: list[dict] = []

    class Stop(Exception):
        pass

    def create(kind, **options):
        seen.append({"kind": kind, **options})
        raise Stop

    monkeypatch.setattr(shared.SharedExecutor, "create", staticmethod(create))
    for opts, want in (({}, tmp_path / "a" / "ray.log"), ({"ray_log": "/elsewhere/r.log"}, "/elsewhere/r.log")):
        out = tmp_path / "a"
        with pytest.raises(Stop):
            run_experiment(spec_of(), out, executor="ray", workers=2, log=quiet, heartbeat_s=None,
                           executor_options=dict(opts))
        assert seen[-1]["kind"] == "ray" and seen[-1]["ray_log"] == want
