# The component ablations of Appendix C (Pusher, 5x5 cold start, paper protocol and budget 750):
# full Auto-Robotist, A1 no Diagnose, A2 no Merge, A3 pure LLM (no GA slots), A4 no L2+L3 in the
# propose prompt, and the GA baseline.  The table gives each variant's best fitness and its change
# relative to the full agent (the paper: A1 -17.8%, A2 -16.4%, A3 -28.6%, A4 -23.0%).
name: ablations-pusher
description: "Pusher 5x5 component ablations (paper Appendix C)"
protocol: paper
seeds: 1
budgets: paper      # Pusher 5x5: 750
tasks: [Pusher-v0]
sizes: [5]
variants:
  - {name: full, method: auto, label: "Auto-Robotist (full)", options: {llm: "openai:gpt-5.5", profile: paper}}
  - {name: a1-no-diagnose, method: auto, label: "A1 no Diagnose", options: {llm: "openai:gpt-5.5", profile: paper, no_diagnose: true}}
  - {name: a2-no-merge, method: auto, label: "A2 no Merge", options: {llm: "openai:gpt-5.5", profile: paper, no_merge: true}}
  - {name: a3-pure-llm, method: auto, label: "A3 pure LLM", options: {llm: "openai:gpt-5.5", profile: paper, pure_llm: true}}
  - {name: a4-no-l2l3, method: auto, label: "A4 no L2+L3", options: {llm: "openai:gpt-5.5", profile: paper, no_l2l3: true}}
  - {name: ga, method: ga, label: GA}
table: {kind: variants, reference: full}
