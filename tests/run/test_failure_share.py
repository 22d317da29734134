"""A run whose evaluations mostly fail stops with a clear reason instead of "finished"."""

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.run.config import RunConfig
from autorobotist.run.loop import failure_stop_reason
from autorobotist.run.runner import start_run
from autorobotist.store import RunStore


def test_failure_stop_reason_threshold():
    assert failure_stop_reason(10, 20, "boom") is None  # exactly half: goes on
    assert failure_stop_reason(11, 20, "boom").startswith("stopped: 11 of the 20 evaluations")
    assert failure_stop_reason(19, 19, "boom") is None  # too few evaluations to judge
    assert failure_stop_reason(25, 25, None, max_share=None) is None


def test_a_run_that_mostly_fails_stops_and_says_so(tmp_path):
    p = make_protocol("debug", {"fail": "raise"})
    cfg = RunConfig("Walker-v0", 5, "ga", 50, "debug", p.params(), 0)
    out = start_run(cfg, tmp_path / "r", executor=InlineExecutor(), progress=False)
    assert out.reason.startswith("stopped: 25 of the 25 evaluations") and "requested failure" in out.reason
    assert "autorobotist doctor" in out.reason
    assert out.evaluations == 25  # it stopped after the first generation, not after spending the budget
    with RunStore.open(tmp_path / "r") as s:
        assert s.status == "stopped"
    few = make_protocol("debug", {"fail": "raise", "fail_prefix": "a"})  # ~1 in 16 bodies fails
    ok = start_run(RunConfig("Walker-v0", 5, "ga", 50, "debug", few.params(), 0), tmp_path / "ok",
                   executor=InlineExecutor(), progress=False)
    assert ok.reason == "finished"
