"""A scripted "language model" for the loopback fake endpoint (:class:`fake_openai.FakeOpenAI`).

:class:`ScriptedModel` reads only what a real model reads, the prompt of each request, and answers the
six operations with well-formed JSON of the schemas in docs/llm-operations.md:

- ``propose_init``: the requested number of random bodies (fully filled 1-4 grids, so always connected);
- ``propose``: per slot, the parent with two or three cells changed (an actuator is always kept), naming
  ``based_on_skill`` / ``intended_leaf_id`` as ``target`` says: ``"slot"`` (the slot's skill and the
  first leaf listed for it), or a fixed ``(skill_id, leaf_id)`` pair such as ``("beta_frame", "pos_0")``;
- ``attribute``: every design to ``attribute_to`` (None: the unassigned pool);
- ``add``: ``no_add``; ``diagnose``: no decision (the observations stay rule-free); ``merge``: no cluster.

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
_LOCAL = re.compile(r"Design local_index=(\d+)")
_GRID = re.compile(r"<(\d+)x\d+ matrix")


def operation_of(prompt: str) -> str:
    """The operation a prompt of the package's templates asks for."""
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


class ScriptedModel:
    """``respond`` hook of :class:`FakeOpenAI` (see the module docstring)."""

    def __init__(self, target: str | tuple[str, str] = "slot", attribute_to: str | None = None,
                 fail_every: int = 0, fail_calls: tuple[int, ...] = (), seed: int = 0) -> None:
        self.target = target
        self.attribute_to = attribute_to
        self.fail_every = fail_every
        self.fail_calls = set(fail_calls)
        self.rng = np.random.default_rng(seed)
        self.verdicts: dict[str, bool] = {}
        self.counts: dict[str, int] = {}
        self.failed: dict[str, int] = {}

    def __call__(self, body: dict[str, Any]) -> Any:
        prompt = str(body["messages"][-1]["content"])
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
                            for _ in range(int(m.group(1)) if m else 1)]}

    def _propose(self, prompt: str) -> dict[str, Any]:
        parent = np.array(json.loads(_PARENT.search(prompt).group(1).replace("\n", "")))
        n_slots = int(_WRITE.search(prompt).group(1))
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
            if self.target == "slot":
                leaves = _LEAF.findall(blocks[i].split("Earlier edits")[0]) if i < len(blocks) else []
                skill, leaf = slots.get(i) or None, (leaves[0] if leaves else None)
            else:
                skill, leaf = self.target
            designs.append({"slot_index": i, "body": child.tolist(), "reasoning": "scripted edit",
                            "based_on_skill": skill, "intended_leaf_id": leaf})
        return {"designs": designs}

    def _attribute(self, prompt: str) -> dict[str, Any]:
        return {"assignments": [{"local_index": int(i), "skill_id": self.attribute_to, "reason": "scripted"}
                                for i in _LOCAL.findall(prompt)]}

    def _add(self, prompt: str) -> dict[str, Any]:
        return {"decision": {"action": "no_add", "inspired_obs_ids": [], "skill": None,
                             "reasoning": {"text": "scripted"}}}

    def _diagnose(self, prompt: str) -> dict[str, Any]:
        return {"leaf_assignments": [], "standalone_new_leaves": []}

    def _merge(self, prompt: str) -> dict[str, Any]:
        return {"clusters": []}
