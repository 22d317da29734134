"""What an A4 (``no_l2l3``) propose prompt says where the template speaks of L2 rules and history.

The package's ``propose`` template tells the model to build on the L2 rules and the parent's history and to
name an ``intended_leaf_id``; an A4 prompt shows neither, so :func:`a4_text` replaces those
passages of the rendered prompt wherever a template holds them verbatim; in the paper's Appendix A template it
removes the words about the history.  The template files, and the sha256 a run keeps of them, stay as they are.
"""

from __future__ import annotations

#: Passages of the ``propose`` template that speak of L2 rules and history (``full``) and what an A4 prompt
#: says instead (under ``no_l2l3`` the prompt shows neither, so it does not ask the model to use
#: them).  Applied to the rendered A4 prompt wherever a template holds the passage verbatim, so the
#: template files (and the sha256 a run keeps of them) stay as they are.
PROPOSE_RULES_TEXT: dict[str, dict[str, str]] = {
    "full": {
        "rules_guidance": (
            "2. The concrete edits come from the L2 rules and the parent's history.\n"
            "   Where they suit this parent, build in the sub-patterns of the positive L2 "
            "rules.\n"
            "   Where they are relevant, steer clear of the failure patterns named by the "
            "negative L2 rules.\n"
            "   Use the history so that no edit is repeated and no edit that already hurt "
            "this parent is tried again.\n"
            "\n"
            "Every history entry is raw evidence and nothing more:\n"
            "- child_fitness: the fitness that the edited child reached\n"
            "- voxel_diff: the cells that changed from the parent to the child\n"
            "- child_body: the complete body of that child\n"
            "Decide for yourself which edits look promising, which look harmful and which "
            "are inconclusive.\n"
        ),
        "leaf_guidance": (
            "- Each design also states `intended_leaf_id`, the L2 rule it tries to realise. "
            "Copy the id exactly as it appears after \"leaf_id=\" in the rules listing (for "
            "example \"pos_0\" or \"neg_1\"); never give the claim text instead. Give null when "
            "the assigned skill has no rules.\n"
        ),
        "leaf_schema": "\"a leaf_id such as pos_0, or null\"",
        "rules_requirements": (
            "- L1 decides the direction of an edit; the L2 rules and the parent's history "
            "decide which cells change.\n"
            "- The history may rule out edits that repeat earlier ones or clearly hurt, but "
            "it never replaces the slot's L1 direction.\n"
        ),
        "history_distinct": "- Each child has to differ from every body listed in the history.\n",
        "history_repeat": "- Never return a child body that already appears in the history.\n",
    },
    "a4": {
        "rules_guidance": (
            "2. The concrete edits are yours to choose: this configuration shows no rules "
            "and no history of earlier edits.\n"
            "   Keep what already works in the parent and change only what moves it towards "
            "the L1 archetype.\n"
        ),
        "leaf_guidance": "- Give null as `intended_leaf_id`: no rules are shown in this configuration.\n",
        "leaf_schema": "null",
        "rules_requirements": "- L1 decides the direction of an edit and which cells change.\n",
        "history_distinct": "",  # "Every design must differ structurally from the parent" stays
        "history_repeat": "",
    },
}


#: Passages of the paper's Appendix A ``propose`` template (``prompts/paper/propose.txt``) that speak of the
#: exact-parent history, and what an A4 prompt says instead: the same text without the history words (an A4
#: prompt shows no history).  Its L2-rule passages stay as the paper wrote them.
PAPER_HISTORY_TEXT: tuple[tuple[str, str], ...] = (
    ("Previous mutation history on this exact parent:\n(not shown in this configuration)\n\n", ""),
    ("2. Tactics from L2 rules and exact-parent history:\n", "2. Tactics from L2 rules:\n"),
    ("   Use exact-parent history to avoid repeats and avoid edits that already failed on this parent.\n", ""),
    ("Each history entry gives you raw evidence only:\n"
     "- the exact child_fitness achieved on this parent\n"
     "- the voxel_diff from parent to child\n"
     "- the full child_body after that mutation\n"
     "\n"
     "Use this evidence directly to judge which edits seem promising, harmful, or ambiguous.\n\n", ""),
    ("- You must produce new child bodies distinct from all history entries listed above.\n", ""),
    ("- L1 chooses the mutation direction; L2 rules and exact-parent history choose the concrete edits\n",
     "- L1 chooses the mutation direction; L2 rules choose the concrete edits\n"),
    ("- History can veto repeated or clearly harmful edits, but it should not replace the assigned L1 direction\n",
     ""),
    ("- Do not repeat any exact child body already present in the history block\n", ""),
)


def a4_text(prompt: str) -> str:
    """``prompt`` (a rendered ``propose`` prompt) with the full agent's rules-and-history passages replaced by A4's
    (the project's templates) and the history passages of the paper's template removed (:data:`PAPER_HISTORY_TEXT`)."""
    for key, full in PROPOSE_RULES_TEXT["full"].items():
        prompt = prompt.replace(full, PROPOSE_RULES_TEXT["a4"][key])
    for full, a4 in PAPER_HISTORY_TEXT:
        prompt = prompt.replace(full, a4)
    return prompt
