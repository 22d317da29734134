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
