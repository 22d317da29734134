"""Record simulator trajectories for comparing simulator builds bit for bit.

``python -m autorobotist.evaluation.sim_trace OUT.npz [--steps N] [--bodies K] [--sizes 5 10]
[--tasks T ...] [--seed S]`` steps every task with ``K`` random bodies per size (drawn with
:func:`autorobotist.design.sample_body` from ``seed + size``, the same for every task) and seeded
uniform random actions, resetting when an episode ends, and writes per (task, size, body):

* ``<key>/pos``, ``<key>/vel``: float64 ``(N, 2, P)``: every point mass after every step;
* ``<key>/obs``: float64 ``(N, D)``; ``<key>/reward``: ``(N,)``; ``<key>/done``: int8 ``(N, 2)``
  (terminated, truncated);

plus ``simulator``: the build id of the process (see :mod:`autorobotist.evaluation.simulator`).
With ``--perturb`` every object other than the robot is moved by ``translate_object`` after a third
of the steps and the episode is reset (``revert``) after two thirds, exercising the code paths that
see a static world change.
Run it once with ``AUTOROBOTIST_SIMULATOR=stock`` and once without, then compare the files.
"""

from __future__ import annotations

import argparse
import contextlib
import io

import numpy as np

from autorobotist.design import sample_body
from autorobotist.evaluation.simulator import simulator_build
from autorobotist.tasks import SIZES, TASKS, make_env


def trace(task: str, size: int, body, steps: int, seed: int, perturb: bool = False) -> dict[str, np.ndarray]:
    """Trajectory of one body under seeded random actions (arrays as in the module docstring)."""
    env = make_env(task, size, body)
    rng = np.random.default_rng(seed)
    low, high, shape = env.action_space.low, env.action_space.high, env.action_space.shape
    pos, vel, obs_log, rewards, done = [], [], [], [], []
    with contextlib.redirect_stdout(io.StringIO()):  # upstream prints "SIMULATION UNSTABLE"
        env.reset(seed=seed)
        sim = env.unwrapped.sim
        for i in range(steps):
            if perturb and i == steps // 3:
                for name in sorted(sim._object_names - {"robot"}):
                    sim.translate_object(0.05, -0.02, name)
            if perturb and i == 2 * steps // 3:
                env.reset(seed=seed)
            obs, reward, terminated, truncated, _ = env.step(rng.uniform(low, high, shape))
            t = sim.get_time()
            pos.append(np.array(sim.pos_at_time(t)))
            vel.append(np.array(sim.vel_at_time(t)))
            obs_log.append(np.asarray(obs, dtype=np.float64).ravel())
            rewards.append(float(reward))
            done.append((bool(terminated), bool(truncated)))
            if terminated or truncated:
                env.reset(seed=seed + i + 1)
    env.close()
    return {
        "pos": np.stack(pos), "vel": np.stack(vel), "obs": np.stack(obs_log),
        "reward": np.array(rewards), "done": np.array(done, dtype=np.int8),
    }


def trace_all(tasks, sizes, bodies: int, steps: int, seed: int, perturb: bool = False) -> dict[str, np.ndarray]:
    """:func:`trace` for every (task, size, body); keys ``"<task>/<size>/<body>/<array>"``."""
    out: dict[str, np.ndarray] = {"simulator": np.array(simulator_build())}
    for size in sizes:
        rng = np.random.default_rng(seed + size)
        drawn = [sample_body(size, rng) for _ in range(bodies)]
        for task in tasks:
            for b, body in enumerate(drawn):
                for name, arr in trace(task, size, body, steps, seed + 1000 * b, perturb).items():
                    out[f"{task}/{size}/{b}/{name}"] = arr
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="record simulator trajectories (see module docstring)")
    ap.add_argument("out")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--bodies", type=int, default=2)
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--perturb", action="store_true", help="translate the world, then reset (see above)")
    args = ap.parse_args(argv)
    np.savez(args.out, **trace_all(args.tasks, args.sizes, args.bodies, args.steps, args.seed, args.perturb))


if __name__ == "__main__":
    main()
