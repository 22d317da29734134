"""Cross-scale transfer end to end at tiny budgets, and the upsampling control."""

import pytest

from autorobotist.cli.main import main
from autorobotist.design.body import Body
from autorobotist.design.ops import upsample
from autorobotist.run.transfer import TransferError, load_source
from autorobotist.run.upsample import upsample_run
from autorobotist.search.auto import AgentConfig, AutoRobotist
from autorobotist.skills.library import SkillLibrary
from autorobotist.store import RunStore


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    d = tmp_path_factory.mktemp("src")
    assert main(["run", "--task", "Carrier-v0", "--size", "5", "--method", "auto", "--llm", "offline",
                 "--budget", "100", "--protocol", "debug", "--out", str(d / "src"), "--executor", "inline",
                 "--quiet"]) == 0
    lib = SkillLibrary.load(d / "src" / "library.json")
    assert lib.skills and any(s.observations for s in lib.skills.values())
    return d / "src"


def test_import_keeps_l1_l2_and_drops_l3(source):
    src_lib = SkillLibrary.load(source / "library.json")
    lib, transfer = load_source(source, "Carrier-v0")
    assert set(lib.skills) == set(src_lib.skills)
    for sid, s in lib.skills.items():
        orig = src_lib.skills[sid]
        assert s.imported and s.source["experiment"] == source.name
        assert s.l1 == orig.l1
        assert [lf.claim for lf in s.leaves] == [lf.claim for lf in orig.leaves]
        assert [lf.avg_gain for lf in s.leaves] == [lf.avg_gain for lf in orig.leaves]
        assert s.observations == [] and all(lf.obs_ids == [] for lf in s.leaves)
    assert not lib.unassigned
    assert transfer.source_grid == 5 and len(transfer.elites) == 5
    fits = [e["fitness"] for e in transfer.elites]
    assert fits == sorted(fits, reverse=True)


def test_prior_only_generations_retrieve_only_imported_skills(source):
    lib, transfer = load_source(source, "Carrier-v0")
    lib.add_skill("native_rail", ["Carrier-v0"], "rail",
                  "a long horizontal rail of rigid voxels carried on several short actuated legs", 0)
    agent = AutoRobotist(AgentConfig(size=10), 100, __import__("numpy").random.default_rng(0), None, "Carrier-v0",
                         library=lib, transfer=transfer)
    for gen in range(5):
        agent.generation = gen
        assert all(s.imported for s in agent._skills())
    agent.generation = 5
    assert "native_rail" in {s.skill_id for s in agent._skills()}


def test_prior_only_window_restricts_sampling_not_attribution(source):
    """Issue 17: in generations 0-4 of a transfer run propose slots sample imported skills only, but
    Attribute and re-attribution route among native skills too, so a skill born in that window gathers
    evidence from its birth."""
    import numpy as np

    from autorobotist.llm import make_backend

    lib, transfer = load_source(source, "Carrier-v0")
    lib.add_skill("native_rail", ["Carrier-v0"], "rail",
                  "a long horizontal rail of rigid voxels carried on several short actuated legs", 0)
    seen = []
    offline = make_backend("offline")

    class Spy(type(offline)):  # the offline heuristic, keeping each attribute context
        def _complete(self, req):
            if req.operation == "attribute":
                seen.append([s["skill_id"] for s in req.context["skills"]])
            return super()._complete(req)

    agent = AutoRobotist(AgentConfig(size=10), 100, np.random.default_rng(0), Spy(), "Carrier-v0", library=lib,
                         transfer=transfer)
    agent.generation = 1
    assert all(s.imported for s in agent._skills())
    obs = [lib.new_observation(upsample(Body.from_list(e["body"])), "Carrier-v0", 10, 1.0, parent_fitness=0.5,
                               generation=1) for e in transfer.elites[:2]]
    agent._attribute(obs, 1)
    assert seen and "native_rail" in seen[0]


@pytest.mark.parametrize("reference", [True, False])
def test_transfer_run_5_to_10(tmp_path, source, reference):
    out = tmp_path / "tgt"
    flag = "--reference" if reference else "--no-reference"
    assert main(["run", "--task", "Carrier-v0", "--size", "10", "--method", "auto", "--llm", "offline",
                 "--budget", "150", "--protocol", "debug", "--out", str(out), "--executor", "inline", "--quiet",
                 "--import-library", str(source), flag]) == 0
    imported = set(SkillLibrary.load(source / "library.json").skills)
    with RunStore.open(out) as s:
        recs = s.evaluations()
        prompts = [r["prompt"] for r in s.llm_records() if r["operation"] == "propose"]
        assert s.config["options"]["import_library"] == str(source)
    assert all(len(r.body) == 10 for r in recs)
    # the paper profile (the default): Propose generations 1..5 (K = 5) assign imported skills only
    assigned = {r.meta.get("assigned_skill") for r in recs if 0 < r.generation <= 5 and r.meta.get("path") == "A"}
    assert assigned and assigned <= imported
    assert prompts and all("=== Transfer Context ===" in p for p in prompts)
    assert all(("do NOT copy" in p) == reference for p in prompts)
    lib = SkillLibrary.load(out / "library.json")
    assert any(s.imported for s in lib.skills.values())
    # LLM mutations at 10x10 stay within 1-10 voxels
    assert all(1 <= r.meta["n_changed"] <= 10 for r in recs if r.origin == "llm")


def test_upsample_control_is_a_run(tmp_path, source, capsys):
    out = upsample_run(source, tmp_path / "up", size=10)
    assert out.reason == "finished" and out.evaluations == 1
    with RunStore.open(tmp_path / "up") as s:
        (rec,) = s.evaluations()
        assert s.config["method"] == "upsample" and len(rec.body) == 10
        assert rec.meta["factor"] == 2
    assert main(["show", str(tmp_path / "up"), "--json"]) == 0
    assert '"evaluations": 1' in capsys.readouterr().out
    with pytest.raises(TransferError, match="larger grid"):
        upsample_run(tmp_path / "up", tmp_path / "up2", size=10)


def test_import_from_a_ga_run_is_refused(tmp_path, capsys):
    assert main(["run", "--task", "Walker-v0", "--budget", "25", "--protocol", "debug", "--out", str(tmp_path / "ga"),
                 "--executor", "inline", "--quiet"]) == 0
    assert main(["run", "--task", "Walker-v0", "--size", "10", "--method", "auto", "--llm", "offline",
                 "--budget", "25", "--protocol", "debug", "--out", str(tmp_path / "t"), "--executor", "inline",
                 "--quiet", "--import-library", str(tmp_path / "ga")]) == 2
    assert "no skill library" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()


def test_transfer_context_reaches_the_first_prompt(source, tmp_path):
    """Issue 12, item 5: generation 0 of a 10x10 transfer run already sees the transfer context, the
    imported skills (L1 + L2) and, with --reference, the source elites."""
    src_lib = SkillLibrary.load(source / "library.json")
    assert main(["run", "--task", "Carrier-v0", "--size", "10", "--method", "auto", "--profile", "auto+", "--llm",
                 "offline", "--budget", "25", "--protocol", "debug", "--out", str(tmp_path / "t"), "--executor",
                 "inline", "--quiet", "--import-library", str(source), "--reference"]) == 0
    with RunStore.open(tmp_path / "t") as s:
        first = s.llm_records()[0]
    assert first["operation"] == "propose_init"
    prompt = first["prompt"]
    assert "=== Transfer context ===" in prompt and "5x5" in prompt and "10x10" in prompt
    assert "Skills of the imported library" in prompt
    for sid in src_lib.skills:
        assert f"skill_id={sid}" in prompt
    if any(s.leaves for s in src_lib.skills.values()):
        assert "- leaf_id=" in prompt
    assert "Reference 1 (fitness" in prompt and "do NOT copy" in prompt
    # without a library the cold-start prompt carries none of it
    assert main(["run", "--task", "Carrier-v0", "--size", "10", "--method", "auto", "--llm", "offline",
                 "--budget", "25", "--protocol", "debug", "--out", str(tmp_path / "plain"), "--executor", "inline",
                 "--quiet"]) == 0
    with RunStore.open(tmp_path / "plain") as s:
        plain = s.llm_records()[0]["prompt"]
    assert "Transfer context" not in plain and "imported library" not in plain and "Reference 1" not in plain
    # the paper's cold start (the default profile): the plain template in a transfer run too
    assert main(["run", "--task", "Carrier-v0", "--size", "10", "--method", "auto", "--llm", "offline",
                 "--budget", "25", "--protocol", "debug", "--out", str(tmp_path / "paper"), "--executor", "inline",
                 "--quiet", "--import-library", str(source), "--reference"]) == 0
    with RunStore.open(tmp_path / "paper") as s:
        paper = s.llm_records()[0]["prompt"]
    assert paper.startswith("You are an expert soft-robot morphology designer")
    assert "Transfer Context" not in paper and "skill_id=" not in paper and "Reference 1" not in paper


@pytest.mark.parametrize("reference", [True, False])
def test_same_grid_transfer_injects_source_elites_only_with_reference(tmp_path, source, reference):
    """Issue 17: ``--no-reference`` means no source elites at all: not shown, and not injected as parents."""
    out = tmp_path / "same"
    assert main(["run", "--task", "Carrier-v0", "--size", "5", "--method", "auto", "--llm", "offline",
                 "--budget", "50", "--protocol", "debug", "--out", str(out), "--executor", "inline", "--quiet",
                 "--import-library", str(source), "--reference" if reference else "--no-reference"]) == 0
    with RunStore.open(out) as s:
        injected = [r for r in s.evaluations() if r.origin == "inject"]
    assert (len(injected) == 5) if reference else not injected
