"""``autorobotist experiment CONFIG --power [--delta D]`` on tiny experiments (``debug`` protocol)."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from autorobotist.cli.commands_experiment import _comparisons
from autorobotist.cli.main import main
from autorobotist.experiment import ExperimentSpec
from autorobotist.experiment.power import bootstrap_diff, seeds_needed
from autorobotist.run.summary import read_summary

TINY = {
    "name": "tiny-power", "protocol": "debug", "params": {"delay_s": 0.0}, "seeds": 3, "budgets": 20,
    "tasks": ["Walker-v0"], "sizes": [5],
    "variants": [{"name": "ga", "method": "ga"}, {"name": "auto", "method": "auto", "options": {"llm": "offline"}}],
    "table": "table1",
}
CONFIGS = Path(__file__).resolve().parents[2] / "src" / "autorobotist" / "configs"
LINE = re.compile(r"Walker 5×5, Auto-Robotist − GA: ([+-]\d+\.\d\d) \[([+-]\d+\.\d\d), ([+-]\d+\.\d\d)\] "
                  r"over 3 and 3 seeds \(run-seed SD (\d+\.\d\d) and (\d+\.\d\d)\); "
                  r"(\d+) seeds per method to detect ([+-]\d+\.\d\d)")


def _experiment(tmp: Path, **over) -> tuple[Path, Path]:
    cfg, out = tmp / "tiny.yaml", tmp / "exp"
    cfg.write_text(yaml.safe_dump({**TINY, **over}))
    assert main(["experiment", str(cfg), "--out", str(out), "--executor", "inline", "--quiet"]) == 0
    return cfg, out


def _power(capsys, cfg: Path, out: Path, *extra: str) -> str:
    capsys.readouterr()
    assert main(["experiment", str(cfg), "--out", str(out), "--power", *extra]) == 0
    return capsys.readouterr().out


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, Path]:
    return _experiment(tmp_path_factory.mktemp("power"))


def _best(out: Path) -> dict[str, list[float]]:
    with open(out / "runs.csv") as fh:
        rows = sorted(csv.DictReader(fh), key=lambda r: int(r["seed"]))
    return {v: [float(r["best_fitness"]) for r in rows if r["variant"] == v] for v in ("ga", "auto")}


def test_power_prints_the_interval_and_the_seeds_needed_from_the_runs_on_disk(tiny, capsys) -> None:
    cfg, out = tiny
    text = _power(capsys, cfg, out)
    best = _best(out)
    assert len(best["ga"]) == len(best["auto"]) == 3
    m = LINE.search(text.split("confirmed fitness:")[0])
    assert m, text
    want = bootstrap_diff(best["auto"], best["ga"], np.random.default_rng(0))
    assert m.group(1) == f"{want.estimate:+.2f}"
    assert (m.group(2), m.group(3)) == (f"{want.low:+.2f}", f"{want.high:+.2f}")
    assert (m.group(4), m.group(5)) == (f"{want.sd_a:.2f}", f"{want.sd_b:.2f}")
    assert int(m.group(6)) == seeds_needed(want.estimate, want.sd_a, want.sd_b)
    assert "10,000 resamples" in text and "alpha 0.05 with power 0.8" in text
    # never confirmed: the confirmed section says so in one line
    assert "confirmed fitness:\n  no run has it" in text

    text = _power(capsys, cfg, out, "--delta", "0.5")
    m = LINE.search(text)
    assert m and m.group(7) == "+0.50" and int(m.group(6)) == seeds_needed(0.5, want.sd_a, want.sd_b)
    assert "detect Δ = 0.5" in text


def test_power_reads_confirmed_fitness_of_confirmed_runs(tiny, capsys) -> None:
    cfg, out = tiny
    runs = sorted(p for p in out.iterdir() if (p / "run.sqlite").exists())
    assert len(runs) == 6
    for run in runs:
        assert main(["confirm", str(run), "--top", "2", "--seeds", "2", "--executor", "inline"]) == 0
    text = _power(capsys, cfg, out)
    conf = {v: [read_summary(out / f"Walker-v0-5x5-{v}-s{s}").confirmed.best.mean for s in range(3)]
            for v in ("ga", "auto")}
    section = text.split("confirmed fitness:")[1]
    m = LINE.search(section)
    assert m, text
    assert m.group(1) == f"{np.mean(conf['auto']) - np.mean(conf['ga']):+.2f}"


def test_power_with_one_seed_says_so_in_one_line(tmp_path, capsys) -> None:
    cfg, out = _experiment(tmp_path, seeds=1, budgets=10)
    text = _power(capsys, cfg, out)
    assert "Walker 5×5, Auto-Robotist − GA: fewer than 2 run seeds per method (1 and 1): no interval or seed count" \
        in text
    # the table itself still has nothing to compare for a kind without comparisons
    none = tmp_path / "none.yaml"
    none.write_text(yaml.safe_dump({**TINY, "seeds": 1, "budgets": 10, "table": "none"}))
    assert main(["experiment", str(none), "--out", str(out), "--power"]) == 0
    assert "no method comparisons in this experiment's table (none)" in capsys.readouterr().out


def test_power_before_any_run_lists_every_comparison(tmp_path, capsys) -> None:
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump({**TINY, "tasks": ["Walker-v0", "Carrier-v0"]}))
    text = _power(capsys, cfg, tmp_path / "nothing-yet")
    head, confirmed = text.split("confirmed fitness:")
    assert head.count("fewer than 2 run seeds per method (0 and 0)") == 2
    assert "Carrier 5×5, Auto-Robotist − GA" in head
    assert "no run has it" in confirmed and not (tmp_path / "nothing-yet").exists()


@pytest.mark.parametrize("args", [["--delta", "0.5"], ["--power", "--delta", "0"], ["--power", "--delta", "nan"],
                                  ["--power", "--delta", "x"], ["--power", "--dry-run"], ["--power", "--tables-only"]])
def test_bad_power_flags_are_refused(tmp_path, capsys, args) -> None:
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(TINY))
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(["experiment", str(cfg), "--out", str(tmp_path / "exp"), *args]))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert ("--delta" in err or "--power" in err) and "Traceback" not in err


def test_comparisons_follow_each_tables_columns() -> None:
    plus = ExperimentSpec.from_dict({**TINY, "variants": [*TINY["variants"], {"name": "auto-plus", "method": "auto",
                                                                                "label": "auto+",
                                                                                "options": {"llm": "offline"}}],
                                     "table": {"kind": "table1", "plus": "auto-plus"}})
    assert [c[2:] for c in _comparisons(plus, [5])] == [("Auto-Robotist − GA", "auto", "ga"),
                                                        ("auto+ − Auto-Robotist", "auto-plus", "auto")]
    two = ExperimentSpec.load(CONFIGS / "quick-table2.yaml")
    got = _comparisons(two, [5, 10])
    assert len(got) == 3 * len(two.tasks) and {c[1] for c in got} == {10}
    assert [c[2:] for c in got[:3]] == [("Auto-Robotist w/ ref − GA", "auto-ref", "ga"),
                                        ("Auto-Robotist w/o ref − GA", "auto-noref", "ga"),
                                        ("Upsampling Auto-Robotist − Upsampling GA", "up-auto", "up-ga")]
    ablation = ExperimentSpec.load(CONFIGS / "ablations-pusher.yaml")
    ref = ablation.table.columns["reference"]
    got = _comparisons(ablation, ablation.sizes)
    assert got and all(c[4] == ref and c[3] != ref for c in got)
    assert len(got) == sum(len(ablation.variant_sizes(v)) for v in ablation.variants if v.name != ref)
