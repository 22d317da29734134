# Table 1 of the paper: 5x5 cold-start search, GA vs Auto-Robotist, with the paper's PPO protocol
# (Appendix B: 512k env steps per body) and budgets.  Cost per seed and the critical path (the wall
# time no number of workers beats): `autorobotist experiment paper-table1.yaml --dry-run`, quoted in
# docs/experiments.md (Ray cluster).
name: paper-table1
description: "5x5 cold-start skill discovery (paper Table 1): GA vs Auto-Robotist, paper protocol and budgets"
protocol: paper
seeds: 1            # the paper reports one run per cell; `seeds: 3` gives mean ± 95% CI (3x the runs)
pop_size: 25
budgets:            # the paper's 5x5 budgets (Section 4.1, Appendix B); the same as `budgets: paper`
  Walker-v0: 250
  BridgeWalker-v0: 250
  Balancer-v0: 500
  Carrier-v0: 500
  Climber-v0: 500
  Jumper-v0: 750
  Pusher-v0: 750
tasks: all
sizes: [5]
variants:
  - name: ga
    method: ga
    label: GA
  - name: auto
    method: auto
    label: Auto-Robotist
    options:
      llm: "openai:gpt-5.5"   # the paper's backbone; needs OPENAI_API_KEY (or OPENAI_BASE_URL)
      profile: paper          # the paper's agent: Appendix A prompts, no rule-conflict resolution, its K and history
  - name: auto-plus           # this project's improvements beside the paper's agent: their gain is a measured column
    method: auto
    label: auto+
    options:
      llm: "openai:gpt-5.5"
      profile: auto+          # docs/agent.md, "Profiles": what each improvement changes
table:
  kind: table1
  plus: auto-plus             # columns "auto+" and "Δ auto+" (auto+ − Auto-Robotist)
