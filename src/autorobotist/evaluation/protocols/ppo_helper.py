"""A PPO env helper process (:mod:`.ppo_envs`): it serves one socket, run after run, until the socket closes.

The learner's side (:class:`~.ppo_envs.TrainingEnvs`) starts it with :data:`~.ppo_envs.HELPER_BOOT` and sends
``init`` (build this run's envs), ``reset``, steps (raw float64 actions), ``episodes``, the critic's half
(``critic``, ``update``), then ``release`` (wait for the next run) or ``close``; :func:`_serve` answers each.
"""

from __future__ import annotations

import contextlib
import pickle
import socket
import sys
import time
from typing import Any

import numpy as np

from autorobotist.design.body import Body
from autorobotist.evaluation.protocols.ppo_channel import SPIN_S, Channel, FrameError
from autorobotist.evaluation.protocols.ppo_envs import (
    _ERROR,
    _FAULT,
    _NORMS,
    _OK,
    _STEP,
    EnvGroup,
    _reply_views,
    norms_from_bytes,
    norms_to_bytes,
)


class _OutOfStep(Exception):
    """A helper got a message it cannot take where it is (unknown, before ``init``, a frame that is not
    what the protocol says is due): answered with ``_FAULT``."""


def _host_critic(msg: tuple[Any, ...]) -> Any:  # pragma: no cover - runs in a helper process
    """The helper's :class:`~.ppo_critic.CriticHost` from the learner's ``critic`` message."""
    import torch

    from autorobotist.evaluation.protocols.ppo_critic import CriticHost, CriticLearner

    _, state, kwargs, batch_size, gather, max_norm = msg
    torch.set_num_threads(1)  # as the learner's process
    return CriticHost(CriticLearner(state, **kwargs), batch_size, gather, max_norm)


class _PeerGone(Exception):
    """The learner's end of the socket has closed (EOF, a broken pipe): the helper ends quietly."""


def _serve(conn: Channel) -> None:  # pragma: no cover - runs in a helper process
    """A helper's loop: build the group on ``init``, answer ``reset`` / steps, stop on ``close``/EOF.

    A learner that has gone (EOF, a broken pipe) ends it quietly, without a traceback; an exception in its
    computation is answered ``_ERROR`` and ends it; a message it cannot take is answered ``_FAULT``: an
    unknown one, after which it goes on, or one out of step (a frame length out of range, bytes that are
    not a message, a message before ``init``), after which it ends."""
    group: EnvGroup | None = None
    step_in: bytearray | None = None  # the step frame read, kept from the first step's length
    step_out: tuple[bytearray, np.ndarray, np.ndarray, np.ndarray] | None = None  # the reply and its views
    critic: Any = None
    critic_cpu = 0.0
    t0 = time.process_time()

    def send(data: bytes | bytearray) -> None:
        try:
            conn.send_bytes(data)
        except OSError as exc:
            raise _PeerGone from exc

    def recv(into: bytearray | None = None) -> bytearray:
        try:
            return conn.recv_bytes(into, spin_s=SPIN_S)
        except FrameError as exc:
            raise _OutOfStep(str(exc)) from exc
        except (EOFError, OSError) as exc:
            raise _PeerGone from exc

    def reply(msg: tuple[Any, ...]) -> None:
        send(_OK + pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL))

    def need(state: Any, what: str) -> Any:
        if state is None:
            raise _OutOfStep(f"{what} before init")
        return state

    while True:
        try:
            data = recv(step_in)
            if data[:1] == _STEP:
                need(group, "a step")
                step_in = data
                actions = np.frombuffer(data, dtype=np.float64, offset=1).reshape(len(group.envs), -1)
                if step_out is None:  # the first step: its result gives the reply's layout
                    obs, rewards, dones = group.step(actions)
                    frame = bytearray(2 + obs.nbytes + 9 * obs.shape[0])
                    frame[:2] = _OK + obs.dtype.char.encode()
                    step_out = (frame, *_reply_views(frame, obs.dtype, *obs.shape))
                    step_out[1][:], step_out[2][:], step_out[3][:] = obs, rewards, dones
                else:  # the envs write into the reply
                    group.step(actions, out=step_out[1:])
                send(step_out[0])
                continue
            try:
                msg = pickle.loads(data)
            except Exception as exc:
                raise _OutOfStep(f"a {len(data)}-byte frame that is not a message") from exc
            if not isinstance(msg, tuple) or not msg or not isinstance(msg[0], str):
                raise _OutOfStep(f"a message of type {type(msg).__name__} (expected a tuple naming it)")
            if msg[0] == "init":
                _, task, size, grid, offset, count, will_host_critic = msg
                if will_host_critic:  # now, while the learner builds its envs, not when it sends the critic
                    import torch
                group = EnvGroup(task, size, Body(np.asarray(grid, dtype=np.int8)), offset, count)
                reply(("ok", None))
            elif msg[0] == "critic":
                critic = _host_critic(msg)
                reply(("ok", None))
            elif msg[0] == "update":
                import torch

                need(critic, "an update")
                c0 = time.process_time()
                critic.begin_update(msg[1], *(torch.from_numpy(a) for a in msg[2:5]),
                                    [torch.from_numpy(p) for p in msg[5]])
                while critic.minibatches_left:  # norms out, the actor's in: both halves compute the clip
                    send(_OK + norms_to_bytes(critic.minibatch_norms()))
                    norms = recv()
                    if norms[:1] != _NORMS:
                        raise _OutOfStep(f"expected the actor's gradient norms, got message {bytes(norms[:1])!r}")
                    critic.clipped_step(norms_from_bytes(norms, offset=1))
                send(_OK + critic.weights().tobytes())
                critic_cpu += time.process_time() - c0
            elif msg[0] == "episodes":
                reply(("returns", need(group, "episodes").episodes(msg[1], msg[2])))
            elif msg[0] == "reset":
                reply(("obs", need(group, "a reset").reset(msg[1])))
            elif msg[0] in ("close", "release"):  # this run's CPU; release: wait for the next run's init
                if group is not None:
                    group.close()
                reply(("cpu", time.process_time() - t0, critic_cpu, group.eval_cpu_s if group is not None else 0.0))
                if msg[0] == "close":
                    return
                group, step_in, step_out, critic, critic_cpu = None, None, None, None, 0.0
                t0 = time.process_time()
            else:  # answered; the stream is still in step
                with contextlib.suppress(_PeerGone):
                    send(_FAULT + f"unknown message {msg[0][:80]!r}".encode())
                continue
        except _PeerGone:
            return
        except _OutOfStep as exc:
            with contextlib.suppress(_PeerGone):
                send(_FAULT + str(exc).encode())
            return
        except Exception as exc:  # reported to the parent, which raises it
            with contextlib.suppress(_PeerGone):
                send(_ERROR + f"{type(exc).__name__}: {exc}".encode())
            return


def helper_main() -> None:  # pragma: no cover - the helper process
    """A helper process: its socket's descriptor is ``sys.argv[1]``; serve it until it closes."""
    import signal
    import warnings

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    warnings.filterwarnings("ignore")
    _serve(Channel(socket.socket(fileno=int(sys.argv[1]))))


if __name__ == "__main__":  # pragma: no cover - the helper process
    helper_main()
