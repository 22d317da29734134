"""A PPO env helper that dies, hangs or goes out of step is the machinery's failure: the evaluation runs
again and gives the undisturbed bits; it is never the body's result (``evaluation/protocols/ppo_envs.py``)."""

from __future__ import annotations

import os
import signal
import struct
import threading
from pathlib import Path

import pytest

from autorobotist.design.samples import sample
from autorobotist.evaluation import EvalJob, InlineExecutor, PoolExecutor
from autorobotist.evaluation.engine import CRASH_ATTEMPTS
from autorobotist.evaluation.protocols import make_protocol, ppo_envs
from autorobotist.evaluation.protocols.ppo import Clock, ShortPPOConfig, train
from autorobotist.evaluation.protocols.ppo_envs import TrainingEnvs
from autorobotist.evaluation.types import InfrastructureError

from .helper_spawns import count_spawns

PARAMS = {"total_timesteps": 512 * 3, "eval_interval": 1}
"""4 updates of 128 steps: about a second on two cores."""


def _job(seed: int = 0) -> EvalJob:
    proto = make_protocol("ppo-short", PARAMS)
    return EvalJob(sample("biped"), "Walker-v0", 5, proto.name, proto.params(), seed)


def _same(a, b) -> None:
    """The same evaluation, bit for bit: fitness, curve, policy bytes."""
    assert a.ok and b.ok, (a.error, b.error)
    assert a.fitness == b.fitness and a.details["eval_curve"] == b.details["eval_curve"]
    assert a.artifacts["policy"] == b.artifacts["policy"]


def _kill_at_step(monkeypatch, step: int, times: int) -> list[int]:
    """Kill -9 the first helper at the ``step``-th step of each of the next ``times`` evaluations."""
    killed: list[int] = []
    count = {"n": 0}
    real = TrainingEnvs.finish_step
    real_init = TrainingEnvs.__init__

    def init(self, *args, **kwargs):
        count["n"] = 0
        real_init(self, *args, **kwargs)

    def finish_step(self, actions):
        count["n"] += 1
        if count["n"] == step and len(killed) < times:
            proc = self.remotes[0].proc
            proc.kill()
            proc.wait()
            killed.append(proc.pid)
        return real(self, actions)

    monkeypatch.setattr(TrainingEnvs, "__init__", init)
    monkeypatch.setattr(TrainingEnvs, "finish_step", finish_step)
    return killed


def test_a_helper_killed_mid_evaluation_is_run_again_with_the_undisturbed_bits(monkeypatch):
    ppo_envs.close_kept()
    job = _job()
    [(_, calm)] = InlineExecutor(cores_per_eval=2).run([job])
    killed = _kill_at_step(monkeypatch, 50, times=1)
    [(_, again)] = InlineExecutor(cores_per_eval=2).run([job])
    assert len(killed) == 1
    _same(again, calm)
    ppo_envs.close_kept()


def test_machinery_that_fails_every_attempt_is_the_bodys_error_after_the_crash_policy(monkeypatch):
    ppo_envs.close_kept()
    killed = _kill_at_step(monkeypatch, 50, times=CRASH_ATTEMPTS)
    [(_, r)] = InlineExecutor(cores_per_eval=2).run([_job()])
    assert len(killed) == CRASH_ATTEMPTS and not r.ok and not r.infrastructure and r.fitness is None
    assert "PPO env helper process died (exit code -9)" in r.error
    assert f"on all {CRASH_ATTEMPTS} attempts" in r.error and r.details["attempts"] == CRASH_ATTEMPTS


def _helpers_of(pid: int) -> list[int]:
    """The PPO env helpers among ``pid``'s child processes."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid and b"ppo_helper" in cmdline:
            out.append(int(entry.name))
    return out


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the helper through /proc")
def test_kill_9_of_a_pool_workers_helper_leaves_every_result_undisturbed():
    """The issue's case from outside: kill -9 of the helper of a pool worker while it evaluates (or holds it
    kept between two evaluations): every result is the undisturbed one, none failed."""
    jobs = [_job(seed) for seed in (0, 1)]
    calm = dict(InlineExecutor(cores_per_eval=2).run(jobs))
    ppo_envs.close_kept()
    victims: list[int] = []
    stop = threading.Event()
    with PoolExecutor(workers=1, cores_per_eval=2) as pool:

        def killer() -> None:  # waits for the state "a helper exists", then kills it
            while not stop.is_set() and not victims:
                for w in list(pool._pool):
                    for pid in _helpers_of(w.proc.pid)[:1]:
                        os.kill(pid, signal.SIGKILL)
                        victims.append(pid)
                stop.wait(0.002)

        thread = threading.Thread(target=killer)
        thread.start()
        try:
            got = dict(pool.run(jobs))
        finally:
            stop.set()
            thread.join()
    assert victims
    for i in range(len(jobs)):
        _same(got[i], calm[i])


def test_a_kept_helper_that_dies_after_the_next_runs_init_is_replaced_by_a_fresh_one(monkeypatch):
    ppo_envs.close_kept()
    started = count_spawns(monkeypatch)
    cfg = ShortPPOConfig(total_timesteps=512 * 2, eval_interval=1)
    body = sample("biped")
    first = train(cfg, body, "Walker-v0", 5, 4, Clock(), Clock(), cores=2)
    assert len(started) == 1 and len(ppo_envs._kept) == 1
    real_init = ppo_envs._RemoteGroup.init

    def init(self, *args, **kwargs):  # the kept helper dies with the init on its way, before it answers
        if self.reused:
            os.kill(self.proc.pid, signal.SIGSTOP)
        real_init(self, *args, **kwargs)
        if self.reused:
            self.proc.kill()
            self.proc.wait()

    monkeypatch.setattr(ppo_envs._RemoteGroup, "init", init)
    second = train(cfg, body, "Walker-v0", 5, 4, Clock(), Clock(), cores=2)
    assert len(started) == 2 and started[0].returncode == -signal.SIGKILL
    assert second.curve == first.curve and second.policy == first.policy
    ppo_envs.close_kept()


@pytest.fixture
def helper():
    """A started helper with one env built (``init``); closed after the test."""
    h = ppo_envs._RemoteGroup()
    h.init("Walker-v0", 5, sample("biped"), 1.0, 1)
    h.wait_ready()
    yield h
    h.close(report=False)


@pytest.mark.parametrize("length", [-1, 2**31 - 1])
def test_a_frame_length_out_of_range_gets_a_clean_refusal_and_no_traceback(helper, capfd, length):
    helper.conn.sock.sendall(struct.pack("!i", length))
    with pytest.raises(InfrastructureError, match=f"refused a message: a frame length of {length} bytes"):
        helper.recv()
    assert helper.proc.wait(timeout=30) == 0
    assert "Traceback" not in capfd.readouterr().err


def test_an_unknown_message_gets_an_error_reply_and_the_helper_goes_on(helper, capfd):
    helper.send(("dance", 1))
    with pytest.raises(InfrastructureError, match="refused a message: unknown message 'dance'"):
        helper.recv()
    helper.send(("reset", [7]))
    assert helper.recv("obs")[1].shape[0] == 1
    helper.close()
    assert helper.proc.returncode == 0 and "Traceback" not in capfd.readouterr().err


def test_a_message_before_init_and_bytes_that_are_no_message_are_refused():
    for frame in (b"S" + bytes(16), b"not a pickle"):
        h = ppo_envs._RemoteGroup()
        try:
            h.send_raw(frame)
            with pytest.raises(InfrastructureError, match="refused a message"):
                h.recv()
            assert h.proc.wait(timeout=30) == 0
        finally:
            h.close(report=False)


def test_a_helper_ignores_ctrl_c(helper):
    os.kill(helper.proc.pid, signal.SIGINT)
    helper.send(("reset", [3]))
    assert helper.recv("obs")[1].shape[0] == 1
    assert helper.proc.poll() is None


def test_a_helper_whose_learner_has_gone_ends_quietly(helper, capfd):
    helper.send(("reset", [3]))  # its answer meets a closed socket
    helper.conn.close()
    assert helper.proc.wait(timeout=30) == 0
    assert "Traceback" not in capfd.readouterr().err


def test_a_hung_helper_is_an_infrastructure_failure_at_the_deadline(helper, monkeypatch):
    monkeypatch.setattr(ppo_envs, "REPLY_DEADLINE_S", 0.1)
    os.kill(helper.proc.pid, signal.SIGSTOP)
    helper.send(("reset", [3]))
    with pytest.raises(InfrastructureError, match=r"did not answer within 0\.1 s"):
        helper.recv("obs")
    monkeypatch.setattr(ppo_envs, "CLOSE_DEADLINE_S", 0.1)
    helper.close()  # unanswered: killed
    assert helper.proc.returncode == -signal.SIGKILL


def test_close_of_a_helper_left_mid_frame_ends_at_its_deadline(helper, monkeypatch):
    """A frame cut short (a Ctrl-C inside the send of a large frame): the helper reads the close as part of
    it and never answers; close() gives up at ``CLOSE_DEADLINE_S`` and the helper ends."""
    monkeypatch.setattr(ppo_envs, "CLOSE_DEADLINE_S", 0.1)
    helper.conn.sock.sendall(struct.pack("!i", 100_000) + bytes(10))
    helper.close()
    assert helper.proc.returncode is not None


def test_a_step_reply_of_the_wrong_size_is_out_of_step(helper):
    helper.send(("reset", [0]))
    helper.obs_dim = helper.recv("obs")[1].shape[1]
    helper.send(("reset", [0]))  # a control reply where the step's reply is read
    with pytest.raises(InfrastructureError, match="where a step's reply was due"):
        helper.recv_step()


@pytest.mark.skipif(not Path("/proc/self/fd").exists(), reason="reads /proc")
def test_a_quiet_workers_helpers_print_nothing_on_its_output(monkeypatch):
    """In an evaluation worker (stdout without EvoGym's chatter) a helper's stdout goes nowhere: no banner,
    no "SIMULATION UNSTABLE" lines; elsewhere it is the caller's stderr."""
    import sys

    from autorobotist.evaluation.worker import _QuietStdout

    loud = ppo_envs._RemoteGroup()
    try:
        assert os.readlink(f"/proc/{loud.proc.pid}/fd/1") == os.readlink("/proc/self/fd/2")
    finally:
        loud.close(report=False)
    monkeypatch.setattr(sys, "stdout", _QuietStdout(sys.stdout))
    quiet = ppo_envs._RemoteGroup()
    try:
        assert os.readlink(f"/proc/{quiet.proc.pid}/fd/1") == "/dev/null"
    finally:
        quiet.close(report=False)


def test_a_run_whose_helper_is_killed_mid_evaluation_equals_an_undisturbed_run(tmp_path, monkeypatch):
    """The issue's case through the run loop: the store holds the undisturbed run's evaluations (the same
    fitness bits), and no failed row."""
    from autorobotist.run.config import RunConfig
    from autorobotist.run.runner import start_run
    from autorobotist.store import RunStore

    proto = make_protocol("ppo-short", PARAMS)
    cfg = RunConfig("Walker-v0", 5, "ga", 3, proto.name, proto.params(), 5, pop_size=3)

    def rows(path: Path) -> list[tuple]:
        with RunStore.open(path) as store:
            return [(r.eval_index, r.body_hash, r.fitness, r.error) for r in store.evaluations()]

    ppo_envs.close_kept()
    start_run(cfg, tmp_path / "calm", executor=InlineExecutor(cores_per_eval=2), progress=False)
    killed = _kill_at_step(monkeypatch, 50, times=1)
    start_run(cfg, tmp_path / "killed", executor=InlineExecutor(cores_per_eval=2), progress=False)
    assert len(killed) == 1
    calm = rows(tmp_path / "calm")
    assert rows(tmp_path / "killed") == calm and len(calm) == 3 and all(r[3] is None for r in calm)
    ppo_envs.close_kept()
