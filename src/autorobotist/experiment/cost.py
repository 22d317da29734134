"""Cost model of one evaluation (core-seconds), for ``autorobotist experiment --dry-run``.

The model counts the env steps a protocol simulates and divides by the simulator speed measured on
this project's reference machine (``bench/RESULTS.md``, "Simulator speed": 2-CPU Intel Xeon, one
pinned core, median steps/s of 5 random bodies), plus a per-step learner cost for PPO:

- ``open-loop``: (screening candidates + CEM samples) × ``screen_steps`` + ``n_final`` × the episode
  length (every candidate × the episode length when ``screen_steps`` is None).  With the defaults that
  is 6,750 steps, ≈ 11 s for a 5×5 Walker body and ≈ 1.5× that at 10×10 (README: ≈ 10 s).
  Bodies with few actuators dedupe to fewer candidates, so this is an upper estimate.
- ``paper`` / ``ppo-short``: training steps × (1 / sim speed + learner cost per step) + the
  deterministic evaluation episodes.  EvoGym 1.0's schedule: updates j = 0 … U with
  U = total_timesteps / 512 (so U + 1 updates), one evaluation after every update with
  ``j % eval_interval == 0`` (j ≥ eval_interval; the paper: 20).  The learner cost per step is the
  one ``bench/bench_protocols.py`` measured for the version-2 recipe (0.43 ms CPU on a loaded
  2-vCPU machine; ≈ 0.19 ms on a zero-cost env, so this is an upper estimate).
- ``debug``: its ``delay_s`` (≈ 0 otherwise).
- other protocols: :data:`UNKNOWN_PROTOCOL_S` per evaluation, flagged as a guess.

The simulator speeds are those of the build in use (:mod:`autorobotist.evaluation.simulator`:
the patched "fast-static" build unless ``AUTOROBOTIST_SIMULATOR=stock``): stock speeds measured on
the reference machine times the patched/stock speed-up that ``bench/bench_sim.py`` measured side by
side (:data:`PATCHED_SPEEDUP`).  On other hardware scale by the ratio of ``bench/bench_sim.py``
speeds.  LLM time of ``auto`` runs with a language-model backend is wall time outside the workers
and is not included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from autorobotist.tasks.registry import TASKS

SIM_STEPS_PER_S: dict[str, tuple[float, float]] = {
    "Walker-v0": (598.0, 407.0),
    "BridgeWalker-v0": (267.0, 209.0),
    "Balancer-v0": (1013.0, 518.0),
    "Carrier-v0": (524.0, 330.0),
    "Climber-v0": (323.0, 230.0),
    "Jumper-v0": (599.0, 314.0),
    "Pusher-v0": (459.0, 306.0),
}
"""Median env steps per second on one core with the stock simulator, (5×5, 10×10), measured by
bench/bench_sim.py on the reference machine (Dec 12, before the simulator patch)."""
PATCHED_SPEEDUP: dict[str, tuple[float, float]] = {
    "Walker-v0": (5.02, 2.69),
    "BridgeWalker-v0": (1.81, 1.73),
    "Balancer-v0": (3.29, 1.99),
    "Carrier-v0": (4.37, 2.51),
    "Climber-v0": (7.54, 3.88),
    "Jumper-v0": (3.91, 2.36),
    "Pusher-v0": (4.16, 2.51),
}
"""Patched / stock simulation speed, (5×5, 10×10): median per-body ratio measured side by side by
bench/bench_sim.py on Dec 16 (bench/RESULTS.md, "Simulator speed"; the run prints this table)."""
REFERENCE_MACHINE = "2-CPU Intel Xeon (bench/RESULTS.md, simulator speed)"
LEARNER_S_PER_STEP = 0.43e-3
"""PPO (version 2, EvoGym 1.0's recipe) cost per training env step beyond simulation (policy inference,
the normaliser, GAE, SGD; one torch thread): 0.43 ms CPU, measured by bench/bench_protocols.py on a
loaded machine (bench/RESULTS.md, "Fitness protocols")."""
PAPER_STEPS = 512_000
UNKNOWN_PROTOCOL_S = 10.0


@dataclass(frozen=True)
class EvalCost:
    """Estimated core-seconds of one evaluation and how the number was obtained."""

    seconds: float
    env_steps: int
    basis: str
    guess: bool = False


def _sps(task: str, size: int, simulator: str) -> float:
    five, ten = SIM_STEPS_PER_S.get(task, (500.0, 330.0))
    sps = five if size <= 5 else ten
    if simulator != "stock":
        up5, up10 = PATCHED_SPEEDUP.get(task, (1.0, 1.0))
        sps *= up5 if size <= 5 else up10
    return sps


def eval_cost(protocol: str, params: dict[str, Any], task: str, size: int,
              simulator: str | None = None) -> EvalCost:
    """Core-seconds of one evaluation of ``protocol`` with ``params`` on ``task`` at ``size``.

    ``simulator`` is ``"stock"`` or ``"patched"``; None: the one ``$AUTOROBOTIST_SIMULATOR`` asks for,
    else the build installed.
    """
    if simulator is None:
        import os

        from autorobotist.evaluation.simulator import ENV_VAR, STOCK, requested, simulator_build

        explicit = bool(os.environ.get(ENV_VAR))
        simulator = requested() if explicit else (STOCK if simulator_build() == STOCK else "patched")
    sps = _sps(task, size, simulator)
    episode = TASKS[task].episode_steps if task in TASKS else 500
    if protocol == "debug":
        delay = float(params.get("delay_s") or 0.0)
        return EvalCost(delay, 0, f"debug: delay_s={delay:g}")
    if protocol == "open-loop":
        ep = int(params.get("episode_steps") or episode)
        n_struct = len(params.get("gaits") or ()) * len(params.get("frequencies") or ())
        if params.get("n_structured") is not None:
            n_struct = min(n_struct, int(params["n_structured"]))
        n_screen = n_struct + int(params.get("n_random", 0))
        n_cem = int(params.get("cem_iterations", 0)) * int(params.get("cem_population", 0))
        screen = params.get("screen_steps")
        if screen is None:
            steps = (n_screen + n_cem) * ep
        else:
            steps = (n_screen + n_cem) * int(screen) + int(params.get("n_final", 0)) * ep
        return EvalCost(steps / sps, steps,
                        f"open-loop: {steps:,} env steps at {sps:.0f} steps/s ({simulator} simulator)")
    if protocol in ("paper", "ppo-short"):
        n_steps = int(params.get("n_envs", 4)) * int(params.get("n_steps", 128))
        total = int(params.get("total_timesteps", PAPER_STEPS))
        last = math.ceil(total / max(1, n_steps))  # updates j = 0 .. last (EvoGym 1.0's termination)
        updates = last + 1
        total = updates * n_steps
        n_eval = max(1, last // max(1, int(params.get("eval_interval", 50))))
        eval_steps = n_eval * episode
        seconds = (total + eval_steps) / sps + total * LEARNER_S_PER_STEP
        return EvalCost(seconds, total + eval_steps,
                        f"{protocol}: {total:,} training steps at {sps:.0f} steps/s ({simulator} simulator) "
                        f"+ {LEARNER_S_PER_STEP * 1e3:.2f} ms/step learner + {n_eval} eval episodes")
    return EvalCost(UNKNOWN_PROTOCOL_S, 0, f"{protocol}: unknown cost, assumed {UNKNOWN_PROTOCOL_S:g} s", True)


def format_duration(seconds: float) -> str:
    """``"42 s"``, ``"12.5 min"``, ``"3.2 h"``, ``"4.1 days"``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.1f} min"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"
