"""PPO's training envs, stepped on one core or on several (EvoGym 1.0 stepped its 4 envs in 4 processes).

:class:`TrainingEnvs` holds the ``n_envs`` envs of one training run and steps them all per call
(each with auto-reset at its episode end, as the training loop needs).  With ``cores = 1`` every env
is a :class:`~autorobotist.tasks.fused.FusedEnv` in this process.  With ``cores = c > 1`` the envs are
split into ``c`` contiguous groups: the first is stepped here, each other one in a helper process
(:data:`HELPER_BOOT`, :mod:`.ppo_helper`; a socket pair, :class:`~.ppo_channel.Channel`); a step
sends every helper its actions, steps the local group, then collects the helpers' results in env
order.  Steps travel as raw float64 bytes (no pickling; control messages are pickled), read into and
written from buffers kept for the run, and each side tries its reads without blocking for up to
``ppo_channel.SPIN_S`` before it blocks: the two processes step in lock-step about every millisecond, and a
process that sleeps for each reply pays a wake-up and cold caches on every step (measured on this
project's VM: a 2-env step cost 1.0–1.5 ms in blocking lock-step against 0.8 ms free-running).
Each env is deterministic and independent of the others, so the fitness is the 1-core fitness bit
for bit (tested).  The first helper also hosts the learner's critic half during updates
(:class:`RemoteCritic`, :mod:`.ppo_critic`); the rest of the learner stays in this process.  The
evaluation episodes are dealt over the processes too (:meth:`TrainingEnvs.episodes`): an episode
depends only on the frozen policy it runs, so any process gives the same return.

Helpers are plain subprocesses (the evaluation pool's workers are daemonic and may not fork
multiprocessing children); one exits when its socket closes, so a killed evaluation leaves none.
A run that ends cleanly hands its helpers back (:meth:`TrainingEnvs.close` with ``keep``): each drops
its envs and critic, says so, and waits for the next run of this process, which then skips the
helper's start (about 1.6 s with torch's import, the critic host's) and its exit (about 0.4 s).  At
most :data:`MAX_KEPT` wait; a run that fails closes its helpers instead, and a helper that does not
answer the hand-back as expected is closed.  A helper computes from what each run sends it (fresh
envs, a fresh critic), so a kept one gives a fresh one's bits (tested).

A helper that dies, hangs past :data:`REPLY_DEADLINE_S` or answers out of step is the machinery's failure,
not the body's: :class:`~autorobotist.evaluation.types.InfrastructureError`, which the executors run again
(a kept helper that fails its readiness check is first replaced by a fresh one).  An exception in a
helper's computation is a RuntimeError, the body's result as it would be in this process.  Helpers ignore
Ctrl-C (the learner's process decides) and end quietly when the learner has gone.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import pickle
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from autorobotist.design.body import Body
from autorobotist.evaluation.protocols.ppo_channel import SPIN_S, Channel, FrameError
from autorobotist.evaluation.types import InfrastructureError

_STEP, _OK, _ERROR, _FAULT, _NORMS = b"S", b"R", b"E", b"F", b"N"
"""Frame tags: a step's actions, a reply, an exception in the helper's computation (the body's, as it would
be in this process), a message the helper could not take (out of step: the machinery's), the actor's norms."""

HELPER_BOOT = ("import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); "
               "from autorobotist.evaluation.protocols.ppo_helper import helper_main; helper_main()")
"""A helper's command (``python -c``): Ctrl-C is ignored before anything is imported (the learner's process
decides what a Ctrl-C does, and a helper prints no traceback for it), then :func:`.ppo_helper.helper_main`."""

REPLY_DEADLINE_S = 300.0
"""Longest wait for a helper's reply (seconds): far above any due answer (a start with torch's import on a
loaded machine, a share of evaluation episodes), so a helper past it has hung: an :class:`InfrastructureError`."""
CLOSE_DEADLINE_S = 10.0
"""Longest wait for a helper's answer to ``close`` / ``release`` (then it is killed)."""

MAX_KEPT = 8
"""Most helpers a process keeps waiting for its next run (:meth:`TrainingEnvs.close`); 0 keeps none.  A kept
critic host holds about 290 MiB resident (torch), an envs-only helper about 60 MiB."""

SELF_SET_ENV = frozenset({"TORCHINDUCTOR_CACHE_DIR"})
"""Variables a library sets in its own process on first use, to what a helper derives for itself alike
(torch sets its inductor cache directory during a first run): a kept helper that started before one was
set still has this process's environment."""


def _environment(environ: Mapping[str, str]) -> dict[str, str]:
    """What a kept helper's environment must equal to serve a run (:func:`_take_kept`)."""
    return {k: v for k, v in environ.items() if k not in SELF_SET_ENV}


def norms_to_bytes(norms: list[Any]) -> bytes:
    """Per-tensor gradient norms (0-d float32 tensors) as the halves send them: their float32 bytes."""
    import torch

    return torch.stack(norms).numpy().tobytes()


def norms_from_bytes(data: bytes | bytearray | memoryview, offset: int = 0) -> list[Any]:
    """:func:`norms_to_bytes`'s norms back (from ``offset``): 0-d float32 tensors of the same values."""
    import torch

    return list(torch.from_numpy(np.frombuffer(data, dtype=np.float32, offset=offset).copy()).unbind())


def _reply_views(frame: bytearray, dtype: np.dtype, k: int, obs_dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A step reply's layout, both sides': ``_OK``, the observations' dtype char, then views of the
    observations ``(k, obs_dim)`` of ``dtype``, the rewards ``(k,)`` float64 and the ends ``(k,)`` bool."""
    n_obs = k * obs_dim * dtype.itemsize
    return (np.frombuffer(frame, dtype=dtype, count=k * obs_dim, offset=2).reshape(k, obs_dim),
            np.frombuffer(frame, dtype=np.float64, count=k, offset=2 + n_obs),
            np.frombuffer(frame, dtype=np.bool_, count=k, offset=2 + n_obs + 8 * k))


class EnvGroup:
    """Envs ``seeds`` of one training run in this process; see :meth:`step`."""

    def __init__(self, task: str, size: int, body: Body, offset: float, count: int) -> None:
        from autorobotist.tasks.envs import make_env
        from autorobotist.tasks.fused import FusedEnv

        self._make = lambda: FusedEnv(make_env(task, size, body), task, offset)
        """A fresh env of this run (the training envs, and one per evaluation episode)."""
        self.envs = [self._make() for _ in range(count)]
        self.eval_cpu_s = 0.0
        """Process CPU seconds spent in :meth:`episodes`."""

    def episodes(self, policies: list[bytes], seed: int) -> list[tuple[float, int]]:
        """One deterministic evaluation episode per policy (:func:`~.ppo_policy.run_episode`), each on a fresh env
        reset with ``seed``: ``[(return, steps), ...]`` in order."""
        from autorobotist.evaluation.protocols.ppo_policy import run_episode

        cpu0 = time.process_time()
        out = []
        try:
            for data in policies:
                env = self._make()
                try:
                    out.append(run_episode(env, data, seed))
                finally:
                    env.close()
        finally:
            self.eval_cpu_s += time.process_time() - cpu0
        return out

    def reset(self, seeds: list[int]) -> np.ndarray:
        """Reset env ``i`` with ``seeds[i]``: observations ``(k, obs_dim)``."""
        return np.stack([env.reset(seed=s) for env, s in zip(self.envs, seeds, strict=True)])

    def step(self, actions: np.ndarray, out: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step env ``i`` with ``actions[i]`` (policy space, ``(k, act_dim)`` float64); an env whose
        episode ended (terminated or truncated) is reset and returns its first observation.
        Returns observations ``(k, obs_dim)``, rewards ``(k,)`` and ends ``(k,)`` bool: new arrays, or
        ``out``'s, written in place (arrays of those shapes from an earlier step of this group: its
        observations' dtype, as a new array takes the first observation's)."""
        k = len(self.envs)
        if out is None:
            obs, rewards, dones = None, np.zeros(k), np.zeros(k, dtype=bool)
        else:
            obs, rewards, dones = out
        for i, env in enumerate(self.envs):
            o, r, terminated, truncated = env.step(actions[i])
            done = terminated or truncated
            if done:  # time-outs are terminal, as in E1
                o = env.reset()
            if obs is None:  # what np.stack gives: the first observation's dtype and width
                obs = np.empty((k, o.shape[0]), o.dtype)
            obs[i] = o
            rewards[i] = r
            dones[i] = done
        assert obs is not None, "a group has at least one env"
        return obs, rewards, dones

    def close(self) -> None:
        for env in self.envs:
            env.close()


class _RemoteGroup:
    """An :class:`EnvGroup` in a helper process.  A helper that dies, hangs past :data:`REPLY_DEADLINE_S`
    or answers out of step raises :class:`~autorobotist.evaluation.types.InfrastructureError` (the
    machinery's failure, run again by the executor); an exception in its computation is a RuntimeError."""

    def __init__(self) -> None:
        """Start a helper process (no envs yet: :meth:`init`).  Its stdout is this process's stderr, or
        nothing where this process keeps EvoGym's chatter off its stdout (an evaluation worker's stdout says
        so: ``drops_simulator_chatter``, :func:`~autorobotist.evaluation.worker.prepare_worker`): the
        simulator's banner and its "SIMULATION UNSTABLE" lines are all a helper prints there."""
        quiet = bool(getattr(sys.stdout, "drops_simulator_chatter", False))
        parent, child = socket.socketpair()
        env = dict(os.environ)
        self.proc = subprocess.Popen(
            [sys.executable, "-c", HELPER_BOOT, str(child.fileno())],
            pass_fds=(child.fileno(),), stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL if quiet else 2, env=env,
        )
        child.close()
        self.conn = Channel(parent)
        self.owner = os.getpid()
        self.environ = env
        """The environment it started with (``AUTOROBOTIST_SIMULATOR`` …): a run with another never gets it
        (:data:`SELF_SET_ENV` aside)."""
        self.reused = False
        """Whether it served an earlier run (kept, :func:`_take_kept`): one that then fails its readiness
        check is replaced by a fresh one (:meth:`TrainingEnvs.__init__`)."""

    @classmethod
    def acquire(cls, task: str, size: int, body: Body, offset: float, count: int,
                critic: bool = False) -> _RemoteGroup:
        """A kept helper of this process that is still alive (:func:`_take_kept`), else a new one, told to
        build ``count`` envs (:meth:`init`)."""
        helper = _take_kept()
        if helper is not None:
            try:
                helper.reused = True
                helper.init(task, size, body, offset, count, critic)
                return helper
            except InfrastructureError:  # it ended while waiting: a new one instead
                helper.close(report=False)
        helper = cls()
        helper.init(task, size, body, offset, count, critic)
        return helper

    def init(self, task: str, size: int, body: Body, offset: float, count: int, critic: bool = False) -> None:
        """Start building this run's ``count`` envs (:meth:`wait_ready` waits for them); ``critic``: this
        helper will host the learner's critic half (it imports torch while starting, if not yet)."""
        self.count = count
        self._send: tuple[bytearray, np.ndarray] | None = None
        """The step frame sent, kept for the run: ``_STEP`` then the actions ``(count, act_dim)`` float64."""
        self._reply: tuple[bytearray, np.ndarray, np.ndarray, np.ndarray] | None = None
        """The step reply read, kept for the run (from the first reply's layout): the frame, and views of
        its observations ``(count, obs_dim)``, rewards ``(count,)`` and ends ``(count,)``."""
        self.obs_dim: int | None = None
        """Observation width, known from the first reset (each step reply carries its own dtype)."""
        self.cpu_s = 0.0
        self.critic_cpu_s = 0.0
        """Of :attr:`cpu_s`, the seconds spent on the learner's critic half (:meth:`TrainingEnvs.host_critic`)."""
        self.eval_cpu_s = 0.0
        """Of :attr:`cpu_s`, the seconds spent on evaluation episodes (:meth:`TrainingEnvs.episodes`)."""
        self.ready = False
        """Whether the helper has said its envs are built (:meth:`wait_ready`): the caller builds its own
        meanwhile, so the helper's start-up (imports, env creation) overlaps the caller's."""
        self.init_args = (task, size, body, offset, count, critic)
        """This run's :meth:`init` arguments (a replacement helper gets the same)."""
        self.send(("init", task, size, body.grid.tolist(), offset, count, critic))

    def wait_ready(self) -> None:
        """Wait for the helper's answer to ``init``; raises (and closes it) if it failed to start."""
        if self.ready:
            return
        try:
            self.recv("ok")
        except RuntimeError:
            self.close()
            raise
        self.ready = True

    def send(self, msg: tuple[Any, ...]) -> None:
        """A control message (pickled)."""
        self._send_bytes(pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL))

    def recv(self, expect: str | None = None, deadline_s: float | None = None) -> Any:
        """A control reply (a tuple; ``expect``: its first item must be that); raises if the helper died,
        hung, reported an error, or sent something else (e.g. the next minibatch's norms of an update that
        the learner left by an exception)."""
        data = self._recv_bytes(deadline_s=deadline_s)
        try:
            reply = pickle.loads(data[1:]) if data[:1] == _OK else None
        except Exception:
            reply = None
        if not isinstance(reply, tuple) or not reply or (expect is not None and reply[0] != expect):
            raise InfrastructureError(f"PPO env helper sent a {len(data)}-byte frame where a reply"
                                      f"{f' {expect!r}' if expect else ''} was due: out of step")
        return reply

    def send_step(self, actions: np.ndarray) -> None:
        """The actions ``(count, act_dim)`` of one step, as raw float64 bytes."""
        if self._send is None or self._send[1].shape != actions.shape:
            frame = bytearray(1 + 8 * actions.size)
            frame[:1] = _STEP
            self._send = frame, np.frombuffer(frame, dtype=np.float64, offset=1).reshape(actions.shape)
        frame, view = self._send
        view[:] = actions
        self._send_bytes(frame)

    def _send_bytes(self, data: bytes) -> None:
        try:
            self.conn.send_bytes(data)
        except OSError as exc:
            raise InfrastructureError(f"PPO env helper process died (exit code {self._exit_code()})") from exc

    def recv_step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The helper's step result: observations ``(count, obs_dim)``, rewards ``(count,)``, ends ``(count,)``.
        They are views of the reply buffer, which the next step overwrites: copy them first (as
        :meth:`TrainingEnvs.finish_step` does)."""
        assert self.obs_dim is not None, "reset() before step()"
        kept = self._reply
        raw = self._recv_bytes(kept[0] if kept is not None else None)
        if kept is not None and raw is kept[0] and raw[1:2] == kept[1].dtype.char.encode():
            return kept[1], kept[2], kept[3]
        try:  # the observations' own dtype, as in-process stacking gives it
            dtype = np.dtype(raw[1:2].decode())
        except (TypeError, ValueError, UnicodeDecodeError):
            dtype = None
        if raw[:1] != _OK or dtype is None or len(raw) != 2 + self.count * (self.obs_dim * dtype.itemsize + 9):
            raise InfrastructureError(f"PPO env helper sent a {len(raw)}-byte frame where a step's reply was due: "
                                      "out of step")
        obs, rewards, dones = _reply_views(raw, dtype, self.count, self.obs_dim)
        self._reply = raw, obs, rewards, dones  # read the next replies into this one's buffer
        return obs, rewards, dones

    def _exit_code(self) -> int | None:
        """The dead helper's exit code (its socket closes a moment before the process is gone)."""
        try:
            return self.proc.wait(timeout=2)
        except subprocess.TimeoutExpired:
            return None

    def send_raw(self, data: bytes) -> None:
        """A raw message (its first byte says what it is)."""
        self._send_bytes(data)

    def recv_raw(self) -> memoryview:
        """A raw reply without its status byte; raises if the helper died, hung or reported an error."""
        data = self._recv_bytes()
        if data[:1] != _OK:
            raise InfrastructureError(f"PPO env helper sent a frame tagged {bytes(data[:1])!r} where a raw reply "
                                      "was due: out of step")
        return memoryview(data)[1:]

    def _recv_bytes(self, into: bytearray | None = None, deadline_s: float | None = None) -> bytearray:
        """The next frame (see :meth:`Channel.recv_bytes`) within ``deadline_s`` (None:
        :data:`REPLY_DEADLINE_S`); the helper's failures raised as their kind."""
        deadline_s = REPLY_DEADLINE_S if deadline_s is None else deadline_s
        try:
            data = self.conn.recv_bytes(into, spin_s=SPIN_S, deadline_s=deadline_s)
        except TimeoutError as exc:
            raise InfrastructureError(f"PPO env helper did not answer within {deadline_s:g} s (hung)") from exc
        except FrameError as exc:
            raise InfrastructureError(f"PPO env helper sent {exc}") from exc
        except (EOFError, OSError) as exc:
            raise InfrastructureError(f"PPO env helper process died (exit code {self._exit_code()})") from exc
        if data[:1] == _ERROR:
            raise RuntimeError(f"PPO env helper failed: {data[1:].decode(errors='replace')}")
        if data[:1] == _FAULT:
            raise InfrastructureError(f"PPO env helper refused a message: {data[1:].decode(errors='replace')}")
        return data

    def release(self) -> bool:
        """Hand the helper back after a clean run: it drops this run's envs and critic and reports this
        run's CPU (:attr:`cpu_s` …); then it waits in this process's kept helpers (:func:`_keep`).  False
        (and the helper closed) where it did not answer as a helper between runs does, or none is kept."""
        try:
            self.send(("release",))
            reply = self.recv("cpu", deadline_s=CLOSE_DEADLINE_S)
        except (OSError, EOFError, RuntimeError):
            reply = None
        if not self._take_cpu(reply):
            self.close()
            return False
        if not _keep(self):
            self.close(report=False)
            return False
        return True

    def _take_cpu(self, reply: Any) -> bool:
        """Take this run's CPU (:attr:`cpu_s` …) from the helper's ``("cpu", total, critic, eval)`` answer
        to ``close`` or ``release``; False where ``reply`` is not one."""
        if not (isinstance(reply, tuple) and len(reply) == 4 and reply[0] == "cpu"):
            return False
        self.cpu_s, self.critic_cpu_s, self.eval_cpu_s = (float(x) for x in reply[1:4])
        return True

    def close(self, report: bool = True) -> None:
        """End the helper (``report``: take this run's CPU from its last answer first)."""
        answered = False
        if self.proc.poll() is None:
            try:
                self.send(("close",))
                reply = self.recv("cpu", deadline_s=CLOSE_DEADLINE_S)
                answered = True
                if report:
                    self._take_cpu(reply)
            except (OSError, EOFError, RuntimeError):
                pass
        with contextlib.suppress(OSError):
            self.conn.close()
        try:
            self.proc.wait(timeout=CLOSE_DEADLINE_S if answered else 1.0)
        except subprocess.TimeoutExpired:  # out of step or hung: it may never read the close
            self.proc.kill()
            self.proc.wait()


_kept: list[_RemoteGroup] = []
"""This process's helpers waiting for its next run (:meth:`_RemoteGroup.release`), oldest first."""
_kept_lock = threading.Lock()


def _take_kept() -> _RemoteGroup | None:
    """The newest kept helper that this process started, that is still running and that started with this
    process's environment as it is now; None if there is none.  Helpers kept by another process (this one
    forked from it) are forgotten, never used: their sockets are shared."""
    environ, me = _environment(os.environ), os.getpid()
    found, dead = None, []
    with _kept_lock:
        for helper in reversed(list(_kept)):
            if helper.owner != me:
                _kept.remove(helper)
            elif helper.proc.poll() is not None:
                _kept.remove(helper)
                dead.append(helper)
            elif _environment(helper.environ) == environ:
                _kept.remove(helper)
                found = helper
                break
    for helper in dead:
        helper.close(report=False)
    return found


def _keep(helper: _RemoteGroup) -> bool:
    """Add ``helper`` to the kept ones (ending the oldest where :data:`MAX_KEPT` are kept already); False
    where none may be kept or it belongs to another process."""
    with _kept_lock:
        if helper.owner != os.getpid() or MAX_KEPT <= 0:
            return False
        _kept.append(helper)
        evicted = _kept[:-MAX_KEPT] if len(_kept) > MAX_KEPT else []
        del _kept[:len(evicted)]
    for old in evicted:
        old.close(report=False)
    return True


def close_kept() -> None:
    """End every helper this process keeps (also at this process's exit)."""
    with _kept_lock:
        helpers = [h for h in _kept if h.owner == os.getpid()]
        _kept.clear()
    for helper in helpers:
        helper.close(report=False)


atexit.register(close_kept)


class TrainingEnvs:
    """The ``n_envs`` training envs of one run, on ``cores`` cores (at most one group per env)."""

    def __init__(self, task: str, size: int, body: Body, offset: float, n_envs: int, cores: int = 1,
                 critic: bool = False) -> None:
        """``critic``: the first helper will host the learner's critic half (:meth:`host_critic`)."""
        if isinstance(cores, bool) or not isinstance(cores, int) or cores < 1:
            raise ValueError(f"cores per evaluation must be an integer >= 1, got {cores!r}")
        groups = min(cores, n_envs)
        counts = [n_envs // groups + (1 if g < n_envs % groups else 0) for g in range(groups)]
        self.counts = counts
        self._rows = [slice(sum(counts[:g]), sum(counts[:g + 1])) for g in range(groups)]
        """Each group's rows of the envs' arrays, in group order."""
        self._out: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        """:meth:`finish_step`'s result arrays on several cores, kept for the run (from its first step)."""
        self._parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        """Each group's rows of :attr:`_out` (views), in group order."""
        self.remotes: list[_RemoteGroup] = []
        self.helper_cpu_s = 0.0
        self.helper_critic_cpu_s = 0.0
        self.helper_eval_cpu_s = 0.0
        try:  # helpers first: they start (imports, envs) while the local group is built
            for g, count in enumerate(counts[1:]):
                self.remotes.append(_RemoteGroup.acquire(task, size, body, offset, count, critic=critic and g == 0))
            self.local = EnvGroup(task, size, body, offset, counts[0])
            for k, remote in enumerate(self.remotes):
                try:
                    remote.wait_ready()
                except InfrastructureError:
                    if not remote.reused:
                        raise
                    # a kept helper that died or went out of step since its last run: a fresh one instead
                    self.remotes[k] = fresh = _RemoteGroup()
                    fresh.init(*remote.init_args)
                    fresh.wait_ready()
        except BaseException:
            self.close()
            raise

    @property
    def cores(self) -> int:
        return 1 + len(self.remotes)

    def reset(self, seeds: list[int]) -> np.ndarray:
        """Reset every env (env ``i`` with ``seeds[i]``): ``(n_envs, obs_dim)``."""
        seeds = list(seeds)
        parts = [seeds[rows] for rows in self._rows]
        for remote, part in zip(self.remotes, parts[1:], strict=True):
            remote.send(("reset", part))
        local = self.local.reset(parts[0])
        out = [local]
        for remote in self.remotes:
            obs = remote.recv("obs")[1]
            remote.obs_dim = obs.shape[1]
            out.append(obs)
        return np.concatenate(out)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step every env with its row of ``actions`` ``(n_envs, act_dim)``; see :meth:`EnvGroup.step`."""
        self.start_step(actions)
        return self.finish_step(actions)

    def start_step(self, actions: np.ndarray) -> None:
        """Send each helper its rows of ``actions`` ``(n_envs, act_dim)``: they step their envs meanwhile
        (nothing to do on one core).  :meth:`finish_step` with the same actions completes the step."""
        for remote, rows in zip(self.remotes, self._rows[1:], strict=True):
            remote.send_step(actions[rows])

    def finish_step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step the local envs with their rows of ``actions`` and collect the helpers' results of
        :meth:`start_step`: :meth:`step`'s observations, rewards and ends, in env order.  On several cores
        they are arrays kept for the run, which the next step overwrites."""
        if not self.remotes:  # one core: the local group is every env
            return self.local.step(actions)
        if self._out is None:  # the first step: its results give the arrays' layout
            results = [self.local.step(actions[self._rows[0]])] + [r.recv_step() for r in self.remotes]
            obs, rewards, dones = (np.concatenate([r[i] for r in results]) for i in range(3))
            self._out = obs, rewards, dones
            self._parts = [(obs[rows], rewards[rows], dones[rows]) for rows in self._rows]
            return self._out
        self.local.step(actions[self._rows[0]], out=self._parts[0])
        for remote, (obs, rewards, dones) in zip(self.remotes, self._parts[1:], strict=True):
            obs[:], rewards[:], dones[:] = remote.recv_step()
        return self._out

    def episodes(self, policies: list[bytes], seed: int) -> list[tuple[float, int]]:
        """One deterministic evaluation episode per policy, each on a fresh env reset with ``seed``
        (:meth:`EnvGroup.episodes`), dealt round-robin over this process and the helpers, which run theirs
        meanwhile: ``[(return, steps), ...]`` in the policies' order.  An episode depends only on its policy,
        so where it runs does not change its result."""
        shares = [policies[g::self.cores] for g in range(self.cores)]
        for remote, share in zip(self.remotes, shares[1:], strict=True):
            if share:
                remote.send(("episodes", share, seed))
        local = self.local.episodes(shares[0], seed)
        results = [local] + [remote.recv("returns")[1] if share else []
                             for remote, share in zip(self.remotes, shares[1:], strict=True)]
        return [results[i % self.cores][i // self.cores] for i in range(len(policies))]

    def host_critic(self, state: dict[str, np.ndarray], kwargs: dict[str, Any], batch_size: int,
                    gather: list[int], max_norm: float) -> RemoteCritic:
        """Move the learner's critic half (:class:`~.ppo_critic.CriticHost`) into the first helper."""
        return RemoteCritic(self.remotes[0], state, kwargs, batch_size, gather, max_norm)

    def close(self, keep: bool = False) -> None:
        """Close the envs; ``keep``: the run ended cleanly, so hand the helpers back for this process's
        next run (:meth:`_RemoteGroup.release`) instead of ending them."""
        local: EnvGroup | None = getattr(self, "local", None)  # None: closed while starting
        if local is not None:
            local.close()
        for remote in self.remotes:
            if keep:
                remote.release()
            else:
                remote.close()
            self.helper_cpu_s += remote.cpu_s
            self.helper_critic_cpu_s += remote.critic_cpu_s
            self.helper_eval_cpu_s += remote.eval_cpu_s
        self.remotes = []


class RemoteCritic:
    """The learner's critic half in a helper (:class:`~.ppo_critic.CriticHost`): each minibatch's value-loss
    backward pass and Adam step run there while the learner does the actor's; the two meet at the
    gradient-norm clip (each sends its per-tensor norms and computes the same coefficient from both
    halves', :func:`~.ppo_critic.combined_coefficient`), and after the update the
    helper's critic weights come back for the next rollout's values.  Tensors travel as raw float32 /
    int64 bytes, so bit for bit."""

    def __init__(self, remote: _RemoteGroup, state: dict[str, np.ndarray], kwargs: dict[str, Any],
                 batch_size: int, gather: list[int], max_norm: float) -> None:
        self.remote = remote
        remote.send(("critic", state, kwargs, batch_size, list(gather), float(max_norm)))
        remote.recv("ok")  # a helper that cannot host it answers _ERROR, which recv raises

    def begin_update(self, lr: float, obs: Any, old_values: Any, returns: Any, perms: list[Any]) -> None:
        """See :meth:`~.ppo_critic.CriticHost.begin_update` (tensors)."""
        self.remote.send(("update", float(lr), obs.numpy(), old_values.numpy(), returns.numpy(),
                          [p.numpy() for p in perms]))

    def minibatch_norms(self) -> list[Any]:
        return norms_from_bytes(self.remote.recv_raw())

    def send_norms(self, norms: list[Any]) -> None:
        """The actor's per-tensor gradient norms of this minibatch (0-d float32 tensors), from which the
        helper computes the clip coefficient, as the learner does, for the critic's step."""
        self.remote.send_raw(_NORMS + norms_to_bytes(norms))

    def end_update(self, layers: list[tuple[Any, Any]]) -> None:
        """Copy the helper's critic weights, after the update, into ``layers`` (the learner's (weight, bias)
        pairs, the value head last)."""
        import torch

        raw = self.remote.recv_raw()
        params = [p for wb in layers for p in wb]
        expected = sum(p.numel() for p in params)
        if len(raw) != 4 * expected:
            raise InfrastructureError(f"PPO env helper sent {len(raw)} bytes of critic weights, expected "
                                      f"{4 * expected}: out of step")
        flat = np.frombuffer(raw, dtype=np.float32)
        start = 0
        with torch.no_grad():
            for p in params:
                p.copy_(torch.from_numpy(flat[start:start + p.numel()].copy()).view(p.shape))
                start += p.numel()
