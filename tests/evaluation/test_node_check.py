"""What a process reports of its evaluation environment, and how reports are compared (no Ray here)."""

from autorobotist.evaluation import node_check
from autorobotist.evaluation.protocols.base import cpu_kind, cpu_model


def test_the_report_names_the_cpu_and_the_comparison_leaves_it_out():
    rep = node_check.environment_report(evaluate=False)
    assert rep["cpu"] == cpu_model() and rep["cpu"]
    other = {**rep, "cpu": "another CPU"}
    assert node_check.compare_reports(rep, other) == []  # a driver need not run on its workers' kind
    assert node_check.compare_reports(rep, {**rep, "code_hash": "0"})  # what must match still does


def test_a_cluster_of_several_cpu_kinds_gets_a_note():
    one = {"cpu": "AMD EPYC"}
    assert node_check.mixed_cpu_note([one, dict(one)]) is None
    note = node_check.mixed_cpu_note([one, {"cpu": "Intel Xeon"}, {}])
    assert note is not None and "3 kinds of CPU" in note and "AMD EPYC; Intel Xeon; unknown CPU" in note
    assert "\n" not in note


def test_cpu_kind_adds_torch_capability_once_torch_is_loaded():
    import torch

    assert cpu_kind() == f"{cpu_model()} ({torch.backends.cpu.get_cpu_capability()})"


def test_the_check_starts_a_ppo_env_helper_once_and_compares_its_step(monkeypatch):
    """A node whose helper cannot start (or steps otherwise than its own process) differs from the driver."""
    from autorobotist.evaluation.protocols import ppo_envs

    assert node_check.probe_helper() == "ok"
    rep = {"probe_helper": "ok"}
    monkeypatch.setattr(ppo_envs, "HELPER_BOOT", "import sys; sys.exit(5)")
    broken = node_check.probe_helper()
    assert broken.startswith("error: InfrastructureError: PPO env helper process died (exit code 5)")
    assert node_check.compare_reports(rep, {"probe_helper": broken}) == [
        f"probe_helper {broken} != driver's ok"]
