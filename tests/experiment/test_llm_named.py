"""Every experiment output names what answered each agent column's LLM calls: the table captions, the
``<column>_llm`` columns of the table CSVs, ``runs.csv``'s ``llm_backend`` / ``agent_profile`` /
``prompt_set``, and the curve legends of the report; a cell whose seeds ran on different setups is flagged."""

import csv
import io
import re
from pathlib import Path

import pytest

from autorobotist.experiment import ExperimentSpec, find_config, plan_experiment, run_experiment, write_summary
from autorobotist.experiment.cost import format_duration
from autorobotist.experiment.plan import estimate
from autorobotist.experiment.tables import MIXED_LLM_FLAG
from autorobotist.llm.offline import OFFLINE_LABEL
from autorobotist.store import RunStore
from autorobotist.store.run import EvalRecord

CONFIGS = Path(__file__).resolve().parents[2] / "src" / "autorobotist" / "configs"
QWEN = "openai:qwen2.5-7b-instruct via 127.0.0.1:8011"


def _spec(**over) -> ExperimentSpec:
    return ExperimentSpec.from_dict({
        "name": "named", "protocol": "debug", "params": {"delay_s": 0.0}, "seeds": 1, "budgets": 30,
        "tasks": ["Walker-v0"], "sizes": [5], "table": "table1",
        "variants": [{"name": "ga", "method": "ga"}, {"name": "auto", "method": "auto", "options": {"llm": "offline"}}],
        **over})


def _rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


def _make_run(path: Path, cfg: dict, fitness: list[float], label: str | None = None) -> None:
    """A finished run store holding ``cfg`` (options as a real run stores them) and ``fitness``."""
    with RunStore.create(path, cfg) as s:
        for i, f in enumerate(fitness):
            s.write_evaluation(EvalRecord(i, i // 5, i % 5, [[1]], f"h{i}", None, "init", {}, f, None, "debug", {},
                                          cfg["seed"], 0.0, False, {}))
        if label is not None:
            s.set_meta("llm_label", label)
        s.set_meta("status", "finished")


def _stored_openai(cfg: dict, model: str = "qwen2.5-7b-instruct", port: int = 8011) -> tuple[dict, str]:
    """``cfg`` as a run against an OpenAI-compatible server stores it (the preflight's model and host)."""
    options = {**cfg["options"], "llm": f"openai:{model}", "llm_host": f"127.0.0.1:{port}"}
    return {**cfg, "options": options}, f"{model} via http://127.0.0.1:{port}/v1"


def test_offline_experiment_names_the_heuristic_in_every_output(tmp_path):
    out = tmp_path / "off"
    res = run_experiment(_spec(), out, executor="inline", log=None)
    assert res.ok
    md = (out / "table1.md").read_text()
    assert f"LLM backend of Auto-Robotist: {OFFLINE_LABEL}." in md
    assert "protocol `debug`" in md  # the protocol stays in the caption
    assert [r["auto_robotist_llm"] for r in _rows(out / "table1.csv")] == [OFFLINE_LABEL]
    runs = {r["variant"]: r for r in _rows(out / "runs.csv")}
    assert runs["auto"]["llm_backend"] == OFFLINE_LABEL and runs["ga"]["llm_backend"] == ""
    assert runs["auto"]["agent_profile"] == runs["auto"]["prompt_set"] == ""


def test_a_model_behind_the_agent_column_is_named_with_its_host(tmp_path):
    qwen = {"name": "auto", "method": "auto", "options": {"llm": "openai:qwen2.5-7b-instruct"}}
    spec = _spec(seeds=2, variants=[{"name": "ga", "method": "ga"}, qwen])
    out = tmp_path / "qwen"
    for p in plan_experiment(spec, out):
        cfg, label = p.config.to_dict(), None
        if p.variant.name == "auto":
            cfg, label = _stored_openai(cfg)
        _make_run(p.path, cfg, [1.0, 2.0, 3.0] * 10, label)
    write_summary(spec, plan_experiment(spec, out), out)
    md = (out / "table1.md").read_text()
    assert f"LLM backend of Auto-Robotist: {QWEN}." in md and MIXED_LLM_FLAG not in md
    assert _rows(out / "table1.csv")[0]["auto_robotist_llm"] == QWEN
    assert {r["llm_backend"] for r in _rows(out / "runs.csv") if r["variant"] == "auto"} == {QWEN}


def test_a_cell_whose_seeds_used_different_models_is_flagged(tmp_path):
    spec = _spec(seeds=3)
    out = tmp_path / "mixed"
    plan = plan_experiment(spec, out)  # planned before the stores exist: one seed's store says another backend
    for p in plan:
        cfg, label = p.config.to_dict(), None
        if p.variant.name == "auto" and p.seed == 2:
            cfg, label = _stored_openai(cfg)
        _make_run(p.path, cfg, [1.0, 2.0, 3.0] * 10, label)
    write_summary(spec, plan, out)
    md = (out / "table1.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("| Walker |"))
    auto_cell = [c.strip() for c in line.strip("|").split("|")][2]
    assert auto_cell.endswith(MIXED_LLM_FLAG)
    per_seed = f"{OFFLINE_LABEL} (seeds 0, 1); {QWEN} (seed 2)"
    assert f"Walker 5×5: auto: its seeds ran on different LLM setups, {per_seed}; its cells ({MIXED_LLM_FLAG})" in md
    assert _rows(out / "table1.csv")[0]["auto_robotist_llm"] == f"mixed: {per_seed}"
    assert (f"LLM backend of Auto-Robotist: {OFFLINE_LABEL} (in Walker 5×5) and {QWEN} (in Walker 5×5); "
            f"its cells marked {MIXED_LLM_FLAG} mix seeds of several.") in md


def test_table2_and_variants_name_each_agent_column_and_the_upsampled_sources(tmp_path):
    spec = ExperimentSpec.from_dict({
        "name": "t2", "protocol": "debug", "seeds": [0], "budgets": 5, "tasks": ["Pusher-v0"],
        "variants": [
            {"name": "ga", "method": "ga", "sizes": [5, 10]},
            {"name": "auto", "method": "auto", "sizes": [5], "options": {"llm": "offline"}},
            {"name": "auto-noref", "method": "auto", "sizes": [10],
             "options": {"llm": "offline", "import_library_from": "auto"}},
            {"name": "auto-ref", "method": "auto", "sizes": [10],
             "options": {"llm": "replay:runs/src", "import_library_from": "auto", "reference": True}},
            {"name": "up-ga", "kind": "upsample", "source": "ga"},
            {"name": "up-auto", "kind": "upsample", "source": "auto"},
        ],
        "table": "table2",
    })
    out = tmp_path / "t2"
    for p in plan_experiment(spec, out):
        cfg = p.config.to_dict() if p.config else {"seed": p.seed, "budget": 1, "method": "upsample", "options": {}}
        label = "replay of qwen via http://h:1/v1 (runs/src)" if p.variant.name == "auto-ref" else None
        _make_run(p.path, cfg, [1.0] * 5 if p.config else [1.0], label)
    write_summary(spec, plan_experiment(spec, out), out)
    md = (out / "table2.md").read_text()
    assert (f"LLM backend of Upsampling Auto-Robotist and Auto-Robotist w/o ref: {OFFLINE_LABEL}. "
            "LLM backend of Auto-Robotist w/ ref: replay of qwen via http://h:1/v1 (runs/src).") in md
    row = _rows(out / "table2.csv")[0]
    assert row["upsample_auto_robotist_llm"] == row["auto_robotist_noref_llm"] == OFFLINE_LABEL
    assert row["auto_robotist_ref_llm"].startswith("replay of qwen")
    runs = {(r["variant"], r["size"]): r["llm_backend"] for r in _rows(out / "runs.csv")}
    assert runs[("up-auto", "10")] == OFFLINE_LABEL and runs[("up-ga", "10")] == ""

    abl = ExperimentSpec.from_dict({
        "name": "abl", "protocol": "debug", "seeds": [0], "budgets": 5, "tasks": ["Pusher-v0"],
        "variants": [{"name": "full", "method": "auto", "options": {"llm": "offline"}},
                     {"name": "a1", "method": "auto", "label": "A1 no Diagnose", "options": {"no_diagnose": True}},
                     {"name": "ga", "method": "ga"}],
        "table": {"kind": "variants", "reference": "full"},
    })
    out2 = tmp_path / "abl"
    for p in plan_experiment(abl, out2):
        cfg, label = p.config.to_dict(), None
        if p.variant.name == "a1":
            cfg, label = _stored_openai(cfg)
        _make_run(p.path, cfg, [8.0] * 5, label)
    write_summary(abl, plan_experiment(abl, out2), out2)
    md2 = (out2 / "variants.md").read_text()
    assert f"LLM backend of full: {OFFLINE_LABEL}. LLM backend of A1 no Diagnose: {QWEN}." in md2
    assert [r["llm"] for r in _rows(out2 / "variants.csv")] == [OFFLINE_LABEL, QWEN, ""]


def test_recorded_profile_and_prompt_set_are_named(tmp_path):
    spec = _spec()
    out = tmp_path / "prof"
    for p in plan_experiment(spec, out):
        cfg = p.config.to_dict()
        if p.variant.name == "auto":
            cfg["options"] = {**cfg["options"], "profile": "careful", "prompts": str(tmp_path / "my-prompts")}
        _make_run(p.path, cfg, [1.0] * 30)
    write_summary(spec, plan_experiment(spec, out), out)
    assert f"LLM backend of Auto-Robotist: {OFFLINE_LABEL}; profile careful; prompts my-prompts." in (
        out / "table1.md").read_text()
    auto = next(r for r in _rows(out / "runs.csv") if r["variant"] == "auto")
    assert (auto["llm_backend"], auto["agent_profile"], auto["prompt_set"]) == (OFFLINE_LABEL, "careful", "my-prompts")


def test_model_names_cannot_inject_markup_into_the_caption(tmp_path):
    spec = _spec()
    out = tmp_path / "evil"
    plan = plan_experiment(spec, out)
    for p in plan:
        cfg = p.config.to_dict()
        if p.variant.name == "auto":
            cfg["options"] = {**cfg["options"], "llm": "openai:<script>x</script>|y"}
        _make_run(p.path, cfg, [1.0] * 30)
    write_summary(spec, plan, out)
    md = (out / "table1.md").read_text()
    assert "<script>" not in md and "openai:&lt;script&gt;x&lt;/script&gt;\\|y" in md


def test_report_curve_legends_name_the_backend(tmp_path):
    from autorobotist.report.data import load_run
    from autorobotist.report.plots import run_label

    auto_cfg, label = _stored_openai({"task": "Walker-v0", "size": 5, "method": "auto", "budget": 5,
                                      "protocol": "debug", "protocol_params": {}, "seed": 0, "pop_size": 25,
                                      "options": {}})
    _make_run(tmp_path / "a", auto_cfg, [1.0] * 5, label)
    run = load_run(tmp_path / "a")
    assert run.llm_setup == QWEN
    assert run_label("a", run.method, run.llm_setup, "baseline") == f"a (auto, baseline: {QWEN})"
    assert run_label("g", "ga") == "g (ga)"


def test_shipped_configs_carry_no_hand_written_cost_estimates():
    """The dry-run is the one source of a config's cost: no core-hours, minutes or hours in its comments."""
    estimate = re.compile(r"core.?hours?|≈|~\s*\d|\d\s*(?:h|hours?|min|minutes?|s|seconds?)\b", re.IGNORECASE)
    for path in sorted(CONFIGS.glob("*.yaml")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            hit = estimate.search(line.partition("#")[2])
            assert hit is None, f"{path.name}:{n} quotes a cost estimate ({hit.group(0)!r}): {line.strip()}"


@pytest.mark.parametrize("name", ["quick-table1", "quick-table2"])
def test_experiments_doc_quotes_the_quick_configs_dry_run(name, tmp_path, monkeypatch):
    """docs/experiments.md quotes the quick configs' cost from the dry-run (the patched simulator, standalone)."""
    monkeypatch.setenv("AUTOROBOTIST_SIMULATOR", "patched")
    monkeypatch.chdir(tmp_path)  # quick-table2's source_experiment: none here, so the standalone cost
    spec = ExperimentSpec.load(find_config(name))
    est = estimate(spec, plan_experiment(spec, tmp_path / name))
    row = next(line for line in (CONFIGS.parents[2] / "docs" / "experiments.md").read_text().splitlines()
               if line.startswith(f"| `{name}.yaml` |"))
    assert f"`--dry-run`: {est.core_s / 3600:,.1f} core-hours" in row
    assert f"≈ {format_duration(est.wall_s(2))} on 2 workers" in row


def test_an_experiment_against_a_fake_openai_server_names_its_model(tmp_path, monkeypatch):
    """A real tiny experiment whose agent asks a loopback OpenAI-compatible fake (tests/llm/fake_openai.py)
    answering as a scripted model: the table, its CSV and runs.csv name the model and the server's host."""
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "llm"))
    from fake_openai import FakeOpenAI
    from scripted_model import ScriptedModel

    for name in ("OPENAI_API_KEY", "OPENAI_BASE_URL", "HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy",
                 "https_proxy", "all_proxy"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    model = "qwen2.5-7b-instruct"
    spec = _spec(variants=[{"name": "ga", "method": "ga"},
                           {"name": "auto", "method": "auto", "options": {"llm": f"openai:{model}"}}])
    with FakeOpenAI(respond=ScriptedModel(), models=[model]) as srv:
        monkeypatch.setenv("OPENAI_BASE_URL", srv.base_url)
        res = run_experiment(spec, tmp_path / "fake", executor="inline", log=None)
        port = srv.base_url.split(":")[2].split("/")[0]
    assert res.ok
    named = f"openai:{model} via 127.0.0.1:{port}"
    out = tmp_path / "fake"
    assert f"LLM backend of Auto-Robotist: {named}." in (out / "table1.md").read_text()
    assert _rows(out / "table1.csv")[0]["auto_robotist_llm"] == named
    assert next(r for r in _rows(out / "runs.csv") if r["variant"] == "auto")["llm_backend"] == named
