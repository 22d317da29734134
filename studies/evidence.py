"""The library's evidence under a scripted "real model" on a loopback endpoint.

``credit``: an in-memory agent run (debug protocol) whose openai backend talks HTTP to the scripted fake
  (tests/llm/scripted_model.py) that always answers ``beta_frame`` / ``pos_0``; the library starts with two
  skills of the task, each with a ``pos_0``.  Counts the eq. 2 updates credited to a rule the slot's prompt
  showed (the slot's skill) and to one it did not.
``flaky``: stored agent runs against endpoints that fail (HTTP 500 to every k-th distinct request, retries
  included) or have one burst of failures; per run the Path A GA-fallback share, the failed share of the
  library-upkeep calls (attribute, add, diagnose, merge: LLM records with an error plus answers the audit
  calls unusable), and whether the cell is flagged at 10 % (this change) or only above 50 % (before).

``polarity``: offline runs (Walker-v0, Pusher-v0; debug protocol): rules whose mean gain has the sign against
  their polarity with support >= 5 at the end, and how many propose prompts of the last generation still list
  such a rule under "L2 positive rules" / "L2 negative rules".

All measure this checkout and, with ``--before-src DIR`` (the ``src`` of a checkout before the change), the
same in a subprocess on that code; every number is computed here from the run stores, not by the package.

Usage::

    PYTHONPATH=src .venv/bin/python studies/evidence.py [--seeds 0 1 2] [--before-src /work/main/src]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests" / "llm"))

TASK = "Pusher-v0"
COND = "a compact block of soft voxels with actuators spread over the lower rows that pushes forward steadily"
ENDPOINTS = {"1 in 3 fails": {"fail_every": 3}, "1 in 5 fails": {"fail_every": 5},
             "burst of 6": {"fail_calls": tuple(range(2, 8))}, "healthy": {}}


def _backend(url: str):
    from autorobotist.llm.openai_backend import OpenAIBackend

    return OpenAIBackend("scripted", api_key="sk-test-0123456789", base_url=url, env={}, seed=0, timeout_s=5.0,
                         sleep=lambda s: None)


def measure_credit(seed: int, budget: int) -> dict:
    import numpy as np
    from fake_openai import FakeOpenAI
    from scripted_model import ScriptedModel

    from autorobotist.design.body import Body
    from autorobotist.evaluation import InlineExecutor
    from autorobotist.evaluation.protocols import make_protocol
    from autorobotist.run.loop import EvalSettings, SearchLoop
    from autorobotist.search.auto import AgentConfig, AutoRobotist
    from autorobotist.skills.library import SkillLibrary
    from autorobotist.tasks import get_task

    lib = SkillLibrary()
    for sid in ("alpha_block", "beta_frame"):
        s = lib.add_skill(sid, [TASK], "block", COND, 0)
        s.new_leaf("positive", "wide_base", "A wide flat base of soft voxels helped the body push.", 0)
    updates: list[tuple[str, int]] = []
    original = SkillLibrary.update_targeted_leaf

    def counting(self, skill, leaf_id, obs):
        updates.append((getattr(skill, "skill_id", skill), obs.obs_id))
        return original(self, skill, leaf_id, obs)

    spec = get_task(TASK)
    cands: dict[str, dict] = {}
    with FakeOpenAI(respond=ScriptedModel(target=("beta_frame", "pos_0"), attribute_to=None, seed=seed)) as srv:
        agent = AutoRobotist(AgentConfig(size=5), budget, np.random.default_rng(seed), _backend(srv.base_url),
                             spec.name, spec.description, library=lib, warn=lambda m: None)
        ask = agent.ask

        def asking():
            out = ask()
            cands.update({c.body.hash: c.meta for c in out})
            return out

        agent.ask = asking
        SkillLibrary.update_targeted_leaf = counting
        try:
            p = make_protocol("debug")
            SearchLoop(agent, EvalSettings(spec.name, 5, "debug", p.params(), seed), InlineExecutor()).run()
        finally:
            SkillLibrary.update_targeted_leaf = original
    obs = {o.obs_id: o for _, o in agent.library.observations()}
    shown = sum(1 for sid, oid in updates
                if cands[Body.from_list(obs[oid].child_body).hash].get("assigned_skill") == sid)
    return {"updates": len(updates), "shown": shown, "unshown": len(updates) - shown}


def measure_flaky(name: str, seed: int, budget: int, root: Path) -> dict:
    from fake_openai import FakeOpenAI
    from scripted_model import ScriptedModel

    from autorobotist.evaluation import InlineExecutor
    from autorobotist.evaluation.protocols import make_protocol
    from autorobotist.run.runner import RunConfig, RunContext, start_run
    from autorobotist.store import RunStore

    p = make_protocol("debug")
    cfg = RunConfig(TASK, 5, "auto", budget, "debug", p.params(), seed, options={"llm": "openai:scripted"})
    out = root / f"{name.replace(' ', '_')}-{seed}"
    with FakeOpenAI(respond=ScriptedModel(seed=seed, **ENDPOINTS[name])) as srv:
        start_run(cfg, out, executor=InlineExecutor(), progress=False, ctx=RunContext(llm=_backend(srv.base_url)))
    with RunStore.open(out, readonly=True) as s:
        evals, recs = s.evaluations(), s.llm_records()
    audit = json.loads((out / "library.json").read_text()).get("audit", [])
    path_a = [r for r in evals if (r.meta or {}).get("path") == "A"]
    ga = sum(r.origin == "fallback" for r in path_a) / len(path_a)
    upkeep = ("attribute", "add", "diagnose", "merge")
    calls = sum(r["operation"] in upkeep for r in recs)
    failed = sum(r["operation"] in upkeep and r.get("error") is not None for r in recs) + sum(
        e.get("event") == "rejected" and "answer unusable" in str(e.get("reason", ""))
        and e.get("op") in (*upkeep, "reattribute") for e in audit)
    share = failed / calls if calls else 0.0
    return {"endpoint": name, "seed": seed, "ga_share": ga, "upkeep_failed": failed, "upkeep_calls": calls,
            "upkeep_share": share, "flag_10": ga > 0.10 or share > 0.10, "flag_50": ga > 0.5}


def measure_polarity(task: str, seed: int, budget: int, root: Path) -> dict:
    import re

    from autorobotist.evaluation import InlineExecutor
    from autorobotist.evaluation.protocols import make_protocol
    from autorobotist.run.runner import RunConfig, RunContext, start_run
    from autorobotist.store import RunStore

    p = make_protocol("debug")
    cfg = RunConfig(task, 5, "auto", budget, "debug", p.params(), seed, options={"llm": "offline"})
    out = root / f"{task}-{seed}"
    start_run(cfg, out, executor=InlineExecutor(), progress=False, ctx=RunContext())
    lib = json.loads((out / "library.json").read_text())
    wrong = []
    for s in lib["skills"].values():
        for pol, leaves in (("positive", s["positive"]), ("negative", s["negative"])):
            for lf in leaves:
                if lf["support"] >= 5 and (lf["avg_gain"] < 0 if pol == "positive" else lf["avg_gain"] > 0):
                    wrong.append((s["skill_id"], lf["leaf_id"], pol, lf["avg_gain"], lf["support"]))
    with RunStore.open(out, readonly=True) as st:
        recs = [r for r in st.llm_records(with_generation=True) if r["operation"] == "propose"]
    last = [r["prompt"] for r in recs if r["_generation"] == max(x["_generation"] for x in recs)] if recs else []
    listed = 0
    for prompt in last:
        for sid, leaf, pol, _, _ in wrong:
            for block in re.split(r"^Slot \d+: ", prompt, flags=re.MULTILINE)[1:]:
                if block.startswith(f"skill_id={sid}\n"):
                    title = "L2 positive rules:" if pol == "positive" else "L2 negative rules:"
                    section = block.split(title)[1].split("L2 ")[0] if title in block else ""
                    listed += f"leaf_id={leaf} " in section
    return {"task": task, "seed": seed, "wrong_sign": len(wrong), "listed_as_polarity": listed,
            "prompts": len(last), "rules": [f"{a}/{b} {c} g={d:+.2f} m={e}" for a, b, c, d, e in wrong]}


def measure(seeds: list[int], budget: int, what: list[str]) -> dict:
    import logging

    logging.disable(logging.WARNING)
    out: dict = {}
    if "credit" in what:
        out["credit"] = [measure_credit(s, 150) for s in seeds]
    with tempfile.TemporaryDirectory() as d:
        if "flaky" in what:
            out["flaky"] = [measure_flaky(n, s, budget, Path(d)) for n in ENDPOINTS for s in seeds]
        if "polarity" in what:
            out["polarity"] = [measure_polarity(t, s, budget, Path(d)) for t in ("Walker-v0", "Pusher-v0")
                               for s in seeds]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--budget", type=int, default=250)
    ap.add_argument("--before-src", default=None)
    ap.add_argument("--what", nargs="+", default=["credit", "flaky", "polarity"],
                    choices=["credit", "flaky", "polarity"])
    ap.add_argument("--json", action="store_true", help="print the raw measurement (used for --before-src)")
    args = ap.parse_args()
    after = measure(args.seeds, args.budget, args.what)
    if args.json:
        print(json.dumps(after))
        return
    sides = {"after": after}
    if args.before_src:
        env = {**os.environ, "PYTHONPATH": args.before_src}
        out = subprocess.run([sys.executable, __file__, "--json", "--budget", str(args.budget), "--seeds",
                              *map(str, args.seeds), "--what", *args.what], env=env, capture_output=True, text=True,
                             check=True)
        sides = {"before": json.loads(out.stdout.strip().splitlines()[-1]), **sides}
    for side, m in sides.items():
        c = m.get("credit", [])
        if c:
            print(f"[{side}] credit (scripted beta_frame/pos_0, budget 150, seeds {args.seeds}): eq. 2 updates "
                  f"{sum(x['updates'] for x in c)}, to shown rules {sum(x['shown'] for x in c)}, "
                  f"to unshown rules {sum(x['unshown'] for x in c)}")
        for name in ENDPOINTS if "flaky" in m else ():
            rows = [r for r in m["flaky"] if r["endpoint"] == name]
            ga = [f"{100 * r['ga_share']:.1f}" for r in rows]
            up = [f"{r['upkeep_failed']}/{r['upkeep_calls']}" for r in rows]
            print(f"[{side}] {name:13s} GA share % {', '.join(ga)}; upkeep failed {', '.join(up)}; "
                  f"flagged at 10%: {sum(r['flag_10'] for r in rows)}/{len(rows)}, "
                  f"above 50% (old flag): {sum(r['flag_50'] for r in rows)}/{len(rows)}")
        for r in m.get("polarity", []):
            print(f"[{side}] offline {r['task']} seed {r['seed']}: rules against their polarity (support >= 5) "
                  f"{r['wrong_sign']} {r['rules']}; listed with their polarity in the last generation's "
                  f"{r['prompts']} propose prompts: {r['listed_as_polarity']} times")


if __name__ == "__main__":
    main()
