# Table 2 of the paper: 5x5 -> 10x10 cross-scale transfer with the paper's PPO protocol and budgets.
# Needs the 5x5 GA and Auto-Robotist runs of each task and seed: finished runs of the same name in
# experiments/paper-table1 are reused; missing ones are run here first.
name: paper-table2
description: "10x10 cross-scale transfer (paper Table 2): upsampling, full search GA, Auto-Robotist w/o and w/ reference"
protocol: paper
seeds: 1
pop_size: 25
source_experiment: experiments/paper-table1
budgets:            # 5x5 sources: the paper's 5x5 budgets; every 10x10 search: 1000 evaluations
  Walker-v0: {5: 250, 10: 1000}
  BridgeWalker-v0: {5: 250, 10: 1000}
  Balancer-v0: {5: 500, 10: 1000}
  Carrier-v0: {5: 500, 10: 1000}
  Climber-v0: {5: 500, 10: 1000}
  Jumper-v0: {5: 750, 10: 1000}
  Pusher-v0: {5: 750, 10: 1000}
tasks: all
variants:
  - name: ga                # the 5x5 source and the 10x10 full-search baseline
    method: ga
    sizes: [5, 10]
  - name: auto              # the 5x5 source of the skill library
    method: auto
    sizes: [5]
    options: {llm: "openai:gpt-5.5", profile: paper}   # the paper's agent (docs/agent.md, "Profiles")
  - name: auto-noref        # 10x10 with the imported 5x5 library, no reference design
    method: auto
    sizes: [10]
    options: {llm: "openai:gpt-5.5", profile: paper, import_library_from: auto, reference: false}
  - name: auto-ref          # 10x10 with the imported library and the 5x5 elite as reference
    method: auto
    sizes: [10]
    options: {llm: "openai:gpt-5.5", profile: paper, import_library_from: auto, reference: true}
  - name: up-ga             # the GA's 5x5 elite tiled 2x2 and evaluated at 10x10
    kind: upsample
    source: ga
  - name: up-auto
    kind: upsample
    source: auto
table: table2
