"""The report reads the run summary: its runs table shows the confirmed fitness ("not confirmed" without one)."""

import re
from pathlib import Path

from autorobotist.cli.main import main
from autorobotist.report.data import load_run
from autorobotist.report.html import write_report
from autorobotist.run.summary import read_summary


def _runs_row(html: str, label: str) -> str:
    table = html[html.index('id="runs"'):]
    table = table[: table.index("</table>")]
    return next(row for row in table.split("<tr>") if f'<span class="run">{label}</span>' in row)


def test_report_runs_table_shows_the_confirmed_fitness(tmp_path: Path) -> None:
    run = tmp_path / "ga"
    assert main(["run", "--task", "Walker-v0", "--budget", "25", "--seed", "2", "--out", str(run), "--protocol",
                 "debug", "--no-cache", "--quiet", "--executor", "inline"]) == 0
    html = write_report([run], tmp_path / "rep").read_text()
    assert "not confirmed" in _runs_row(html, "ga")
    assert main(["confirm", str(run), "--top", "2", "--seeds", "3", "--no-cache", "--executor", "inline"]) == 0
    summary = read_summary(run)
    assert load_run(run).summary == summary  # the report and show read one summary
    best = summary.confirmed.best
    assert best is not None and len(best.fitness) == 3
    html = write_report([run], tmp_path / "rep2").read_text()
    row = _runs_row(html, "ga")
    assert f"{best.mean:.3f} [{best.low:.3f}, {best.high:.3f}] over 3 fresh seeds" in row
    assert f"{summary.best_fitness:.3f}" in row  # the maximal fitness beside it, as stored by the search
    cards = re.findall(r"confirmed, mean over 3 fresh seeds: [0-9.]+", html)
    assert len(cards) >= 2  # the two confirmed elites' cards


def test_report_compare_table_shows_both_runs_confirmed_fitness(tmp_path: Path) -> None:
    common = ["--task", "Walker-v0", "--budget", "20", "--protocol", "debug", "--no-cache", "--quiet", "--executor",
              "inline"]
    a, g = tmp_path / "a", tmp_path / "g"
    assert main(["run", *common, "--seed", "1", "--out", str(a)]) == 0
    assert main(["run", *common, "--seed", "2", "--out", str(g)]) == 0
    assert main(["confirm", str(g), "--top", "1", "--seeds", "2", "--no-cache", "--executor", "inline"]) == 0
    html = write_report([a], tmp_path / "rep", baseline=g).read_text()
    table = html[html.index('<table class="compare">'):]
    table = table[: table.index("</table>")]
    assert "<th>A confirmed</th><th>G confirmed</th>" in table
    best = read_summary(g).confirmed.best
    row = next(r for r in table.split("<tr>") if "<td>a</td>" in r)
    assert f"<td>not confirmed</td><td>{best.mean:.3f}</td>" in row
