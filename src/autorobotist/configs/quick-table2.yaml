# The grid of paper-table2, small enough for a workstation (its cost, less when the 5x5 runs of
# quick-table1 are reused: `autorobotist experiment quick-table2 --dry-run`):
# the light open-loop protocol of quick-table1, the same 5x5 budgets, 40 evaluations per 10x10 search.
name: quick-table2
description: "paper Table 2 grid, light open-loop protocol, small budgets"
protocol: open-loop
params:
  n_structured: 6
  n_random: 2
  cem_iterations: 1
  cem_population: 6
  screen_steps: 50
  n_final: 1
  episode_steps: 200
seeds: 1
source_experiment: experiments/quick-table1
budgets:
  scale: 0.2        # 5x5 sources as in quick-table1
  10: 40            # every 10x10 search
tasks: all
variants:
  - {name: ga, method: ga, sizes: [5, 10]}
  - {name: auto, method: auto, sizes: [5]}
  - {name: auto-noref, method: auto, sizes: [10], options: {import_library_from: auto, reference: false}}
  - {name: auto-ref, method: auto, sizes: [10], options: {import_library_from: auto, reference: true}}
  - {name: up-ga, kind: upsample, source: ga}
  - {name: up-auto, kind: upsample, source: auto}
table: table2
