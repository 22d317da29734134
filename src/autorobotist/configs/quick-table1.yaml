# The grid of paper-table1, small enough for a workstation (its cost: `autorobotist experiment
# quick-table1 --dry-run`): the open-loop protocol with light settings (a 200-step episode, few gait
# candidates, one refinement round) and a fifth of the paper's budgets.
# Fitness values are NOT comparable with the paper's (no PPO, 200-step episodes); the pipeline is.
name: quick-table1
description: "paper Table 1 grid, light open-loop protocol, 0.2 x the paper's budgets"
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
budgets:
  scale: 0.2        # Walker/BridgeWalker 50, Balancer/Carrier/Climber 100, Jumper/Pusher 150
tasks: all
sizes: [5]
variants:
  - name: ga
    method: ga
    label: GA
  - name: auto
    method: auto
    label: Auto-Robotist
    # no llm option: the model of OPENAI_BASE_URL's server when that is set, openai:gpt-5.5 when only
    # OPENAI_API_KEY is, else the offline heuristic (the tables and runs.csv name which one ran)
table: table1
