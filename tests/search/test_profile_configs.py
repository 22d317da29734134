"""The shipped paper configs run the paper's agent (``profile: paper``), and ``paper-table1`` measures ``auto+``
beside it: its Table 1 has the columns ``auto+`` and ``Δ auto+``."""

from autorobotist.experiment import ExperimentSpec, find_config
from autorobotist.experiment.tables import table1


def test_paper_configs_run_the_papers_agent_and_table1_measures_auto_plus():
    t1 = ExperimentSpec.load(find_config("paper-table1"))
    profiles = {v.name: v.options.get("profile") for v in t1.variants if v.method == "auto"}
    assert profiles == {"auto": "paper", "auto-plus": "auto+"}
    assert t1.table.columns["plus"] == "auto-plus"
    table = table1(t1, {})
    assert table.headers[-2:] == ["auto+", "Δ auto+"]
    assert "Δ auto+ = auto+ − Auto-Robotist" in table.caption
    t2 = ExperimentSpec.load(find_config("paper-table2"))
    assert {v.options.get("profile") for v in t2.variants if v.method == "auto"} == {"paper"}
    quick = ExperimentSpec.load(find_config("quick-table1"))
    plain = table1(quick, {})
    assert plain.keys == ["ga", "auto_robotist", "delta", "S", "L"] and plain.extra_keys == ["auto_robotist_llm"]


def test_table1_measures_the_gain_of_auto_plus_and_names_each_profile():
    from autorobotist.experiment.tables import RunResult
    from autorobotist.llm.describe import agent_setup

    spec = ExperimentSpec.load(find_config("paper-table1"))
    spec.tasks = ["Walker-v0"]
    best = {"ga": 1.0, "auto": 2.0, "auto-plus": 2.5}
    results = {}
    for v in spec.variants:
        setup = agent_setup(v.options) if v.method == "auto" else None
        results[("Walker-v0", 5, v.name, 0)] = RunResult(f"w-{v.name}", "Walker-v0", 5, v.name, 0, "finished",
                                                         [0.5, best[v.name]], 2, setup=setup)
    table = table1(spec, results)
    (row,) = table.rows
    cells = dict(zip(table.keys, row[2], strict=True))
    assert cells["plus"].value == 2.5 and cells["plus_delta"].value == 0.5 and cells["delta"].value == 1.0
    assert row[3]["auto_robotist_llm"].endswith("profile paper")
    assert row[3]["plus_llm"].endswith("profile auto+")
