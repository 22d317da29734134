"""A scripted "language model" for the loopback fake endpoint (:class:`fake_openai.FakeOpenAI`).

:class:`ScriptedModel` reads only what a real model reads, the prompt of each request, and answers the
six operations with well-formed JSON of the schemas in docs/llm-operations.md:

- ``propose_init``: the requested number of random bodies (fully filled 1-4 grids, so always connected);
- ``propose``: per slot, the parent with two or three cells changed (an actuator is always kept), naming
  ``based_on_skill`` / ``intended_leaf_id`` as ``target`` says: ``"slot"`` (the slot's skill and the
  first leaf listed for it), or a fixed ``(skill_id, leaf_id)`` pair such as ``("beta_frame", "pos_0")``;
- ``attribute``: every design to ``attribute_to``: ``"first"`` (the first skill listed), a skill id, or
  None (the unassigned pool);
- ``add``: with ``add=True`` a new skill (the next unused id of :data:`SKILL_IDS`) inspired by the first
  strong design with gain > 0, else ``no_add``;
- ``diagnose``: each rule-free observation with gain > 0 matches the first positive leaf (or creates
  ``wide_base``), with gain < 0 the first negative one (or creates ``top_heavy``), else ``no_leaf``;
- ``merge``: no cluster.

``fixed_heavy=True`` turns 10 non-empty cells of every proposed child into FIXED (5), a body the agent
must refuse rather than "repair".

``fail_every=k`` answers HTTP 500 to every k-th distinct request (a retry of a failed request, the same
JSON body, fails again), as a partly failing hosted endpoint does; ``fail_calls`` lists more distinct
requests (0-based) to fail, e.g. a burst.  ``counts`` tallies the operations answered.
"""

from __future__ import annotations

import hashlib
import json
import re
from typing import Any

import numpy as np

_PARENT = re.compile(r"Parent design to edit \(fitness = [^)]*\):\n(\[\[.*?\]\])", re.DOTALL)
_SLOT = re.compile(r"^Slot (\d+): (?:skill_id=(\S+)|no skill assigned)", re.MULTILINE)
_LEAF = re.compile(r"leaf_id=(\S+)")
_WRITE = re.compile(r"Write exactly (\d+) edited")
_CREATE = re.compile(r"Create exactly (\d+) robot bodies")
#: The paper's prompt set (prompts/paper/) in the wording of the project's set, which the answers parse.
_PAPER_WORDING = (
    ("Here is the parent design to mutate (fitness=", "Parent design to edit (fitness = "),
    ("Propose exactly ", "Write exactly "), (" new mutations of this parent", " edited children"),
    ("Generate exactly ", "Create exactly "), (" diverse robot designs", " robot bodies"),
    ("Skill assignments for this proposal batch:", "Skill assigned to each slot"),
    ("Previous mutation history on this exact parent:", "Earlier edits"),
    ("Designs to classify:", "Designs to sort"),
    ("Low-fitness designs", "Weakest designs"),
    ("Existing skills for this task", "Skills already registered"),
    ("add useful L1 structural skill identities", "register it as an L1 skill identity"),
    ("You are diagnosing L2 leaves", "You diagnose the L2 leaves"),
    ("Existing L2 leaves (with current statistics):\n", "Current L2 leaves, with their statistics:\n"),
    ("Unassigned observations (need leaf decisions):\n", "Observations without a leaf (each needs a decision):\n"),
)


def project_wording(prompt: str) -> str:
    """``prompt`` with the paper set's phrases replaced by the project set's (a no-op on the latter)."""
    for paper, ours in _PAPER_WORDING:
        prompt = prompt.replace(paper, ours)
    return prompt
_LOCAL = re.compile(r"Design local_index=(\d+)")
_GRID = re.compile(r"<(\d+)x\d+ matrix")
_OBS = re.compile(r"obs_id=(\d+) fitness=\S+ gain=(\S+)")
_SKILL = re.compile(r"^- skill_id=(\S+)", re.MULTILINE)
SKILL_IDS = ("wide_block", "tall_frame", "low_crawler", "split_walker", "arched_body", "dense_pusher")
CONDITION = ("a compact body of soft voxels with actuators spread along its base that pushes forward steadily "
             "on flat ground")


def operation_of(prompt: str) -> str:
    """The operation a prompt of the package's templates (either set) asks for."""
    prompt = project_wording(prompt)
    if "Parent design to edit" in prompt:
        return "propose"
    if "Create exactly" in prompt:
        return "propose_init"
    if "Designs to sort" in prompt:
        return "attribute"
    if "register it as an L1 skill identity" in prompt:
        return "add"
    if "You diagnose the L2 leaves" in prompt:
        return "diagnose"
    return "merge"


def _count(m: re.Match[str] | None, default: int) -> int:
    return int(m.group(1)) if m else default


class ScriptedModel:
    """``respond`` hook of :class:`FakeOpenAI` (see the module docstring)."""

    def __init__(self, target: str | tuple[str, str] = "slot", attribute_to: str | None = "first",
                 add: bool = True, fail_every: int = 0, fail_calls: tuple[int, ...] = (), seed: int = 0,
                 fixed_heavy: bool = False) -> None:
        self.fixed_heavy = fixed_heavy
        self.target = target
        self.attribute_to = attribute_to
        self.add = add
        self.fail_every = fail_every
        self.fail_calls = set(fail_calls)
        self.rng = np.random.default_rng(seed)
        self.verdicts: dict[str, bool] = {}
        self.counts: dict[str, int] = {}
        self.failed: dict[str, int] = {}

    def __call__(self, body: dict[str, Any]) -> Any:
        prompt = project_wording(str(body["messages"][-1]["content"]))
        op = operation_of(prompt)
        key = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
        if key not in self.verdicts:
            n = len(self.verdicts)
            self.verdicts[key] = n in self.fail_calls or bool(self.fail_every and n % self.fail_every
                                                                 == self.fail_every - 1)
            if self.verdicts[key]:
                self.failed[op] = self.failed.get(op, 0) + 1
        if self.verdicts[key]:
            return "500"
        self.counts[op] = self.counts.get(op, 0) + 1
        return ("ok", json.dumps(getattr(self, f"_{op}")(prompt)))

    # ----- answers ------------------------------------------------------------------------------
    def _random_body(self, n: int) -> list[list[int]]:
        g = self.rng.integers(1, 5, size=(n, n))
        g[int(self.rng.integers(n)), int(self.rng.integers(n))] = 3
        return g.tolist()

    def _propose_init(self, prompt: str) -> dict[str, Any]:
        m, g = _CREATE.search(prompt), _GRID.search(prompt)
        n = int(g.group(1)) if g else 5
        return {"designs": [{"body": self._random_body(n), "reasoning": "random"}
                            for _ in range(_count(m, 1))]}

    def _propose(self, prompt: str) -> dict[str, Any]:
        parent = np.array(json.loads(_PARENT.search(prompt).group(1).replace("\n", "")))
        n_slots = _count(_WRITE.search(prompt), 1)
        slots = {int(i): sid for i, sid in _SLOT.findall(prompt)}
        blocks = re.split(r"^Slot \d+: ", prompt.split("Skill assigned to each slot")[1], flags=re.MULTILINE)[1:]
        designs = []
        for i in range(n_slots):
            child = parent.copy()
            cells = [tuple(c) for c in np.argwhere(child > 0)]
            for k in self.rng.choice(len(cells), size=min(3, len(cells)), replace=False):
                r, c = cells[int(k)]
                child[r, c] = int(self.rng.choice([v for v in (1, 2, 3, 4) if v != child[r, c]]))
            if not np.isin(child, (3, 4)).any():
                child[cells[0]] = 3
            if self.fixed_heavy:
                for r, c in [tuple(x) for x in np.argwhere(child > 0)][:10]:
                    child[r, c] = 5
            if self.target == "slot":
                leaves = _LEAF.findall(blocks[i].split("Earlier edits")[0]) if i < len(blocks) else []
                skill, leaf = slots.get(i) or None, (leaves[0] if leaves else None)
            else:
                skill, leaf = self.target
            designs.append({"slot_index": i, "body": child.tolist(), "reasoning": "scripted edit",
                            "based_on_skill": skill, "intended_leaf_id": leaf})
        return {"designs": designs}

    def _attribute(self, prompt: str) -> dict[str, Any]:
        sid = self.attribute_to
        if sid == "first":
            listed = _SKILL.findall(prompt.split("Designs to sort")[0])
            sid = listed[0] if listed else None
        return {"assignments": [{"local_index": int(i), "skill_id": sid, "reason": "scripted"}
                                for i in _LOCAL.findall(prompt)]}

    def _add(self, prompt: str) -> dict[str, Any]:
        strong = prompt.split("Weakest designs")[0]
        good = [int(o) for o, g in _OBS.findall(strong) if g not in ("null", "None") and float(g) > 0]
        taken = set(_SKILL.findall(prompt.split("Skills already registered")[-1]))
        free = [s for s in SKILL_IDS if s not in taken]
        if not (self.add and good and free):
            return {"decision": {"action": "no_add", "inspired_obs_ids": [], "skill": None,
                                 "reasoning": {"text": "scripted"}}}
        skill = {"skill_id": free[0], "task_family": [], "l1": {"structure": "block", "condition": CONDITION},
                 "l2": {"positive": [], "negative": []}, "l3": {"observations": []}}
        return {"decision": {"action": "add", "inspired_obs_ids": good[:1], "skill": skill,
                             "reasoning": {"duplicate_risk": "low", "text": "scripted"}}}

    def _diagnose(self, prompt: str) -> dict[str, Any]:
        leaves = json.loads(prompt.split("Current L2 leaves, with their statistics:\n")[1]
                            .split("\n\nObservations without a leaf")[0])
        pending = json.loads(prompt.split("Observations without a leaf (each needs a decision):\n")[1]
                             .split("\n\nContext observations")[0])
        first = {pol: next((lf["leaf_id"] for lf in leaves if lf["polarity"] == pol), None)
                 for pol in ("positive", "negative")}
        out = []
        for o in pending:
            g = o.get("gain")
            pol = None if g is None or g == 0 else "positive" if g > 0 else "negative"
            if pol is None or first[pol] == "new":
                out.append({"obs_id": o["obs_id"], "decision": "no_leaf"})
            elif first[pol] is not None:
                out.append({"obs_id": o["obs_id"], "decision": "match_existing", "leaf_id": first[pol]})
            else:
                claim = "wide_base" if pol == "positive" else "top_heavy"
                out.append({"obs_id": o["obs_id"], "decision": "new_leaf", "polarity": pol, "claim": claim,
                            "description": f"A scripted {pol} rule about the {claim.replace('_', ' ')} of the body."})
                first[pol] = "new"  # one new leaf per polarity per answer
        return {"leaf_assignments": out, "standalone_new_leaves": []}

    def _merge(self, prompt: str) -> dict[str, Any]:
        return {"clusters": []}
