"""Cost model of one evaluation (core-seconds), for ``autorobotist experiment --dry-run``.

The model counts the env steps a protocol simulates and divides by the simulator speed measured on
this project's reference machine (``bench/RESULTS.md``, "Simulator speed": 2-CPU Intel Xeon, one
pinned core, median steps/s of 5 random bodies), plus a per-step learner cost for PPO:

- ``open-loop``: (screening candidates + CEM samples) × ``screen_steps`` + ``n_final`` × the episode
  length (every candidate × the episode length when ``screen_steps`` is None).  With the defaults that
  is 6,750 steps, ≈ 11 s for a 5×5 Walker body with the stock build and ≈ 1.5× that at 10×10.
  Bodies with few actuators dedupe to fewer candidates, so this is an upper estimate.
- ``paper`` / ``paper-decay`` / ``ppo-short``: training steps × (the simulator's cost per training step + the PPO
  env-side cost + the learner cost per step) + the deterministic evaluation episodes (simulator and
  env side).  The simulator's cost is the one measured on a PPO run's own actions
  (:data:`TRAIN_SIM_S_PER_STEP`), not the random-action speed of ``bench/bench_sim.py``, which is
  1.2–2× faster than what training sees.  EvoGym 1.0's schedule: updates
  j = 0 … U with U = total_timesteps / 512 (so U + 1 updates), one evaluation after every update with
  ``j % eval_interval == 0`` (j ≥ eval_interval; the paper: 20).
- ``debug``: its ``delay_s`` (≈ 0 otherwise).
- other protocols: :data:`UNKNOWN_PROTOCOL_S` per evaluation, flagged as a guess.

The simulator speeds are those of the build in use (:mod:`autorobotist.evaluation.simulator`:
the patched "fast-static" build unless ``AUTOROBOTIST_SIMULATOR=stock``): stock speeds measured on
the reference machine times the patched/stock speed-up that ``bench/bench_sim.py`` measured side by
side (:data:`PATCHED_SPEEDUP`).  On other hardware scale by the ratio of ``bench/bench_sim.py``
speeds.

**Wall time** (the dry-run's critical path, :func:`run_path`): a run's generations go one after the
other, each waiting for its slowest body and then for the agent's LLM calls.  The slowest body of a
generation is taken as a full n×n grid: the simulation part of its cost scaled by n² over the median
voxel count of the bodies the speeds were measured on (:data:`MEDIAN_VOXELS`; an upper estimate, the
simulator's cost grows about linearly with the voxels), the env-side and learner parts unchanged;
with ``cores_per_eval`` c its training envs' part is spread over c cores (:meth:`EvalCost.wall_s`; core-hours
are not).  The LLM phase of a
generation of an ``auto`` run with a language model is a stated per-call latency (``--llm-latency``,
:data:`LLM_LATENCY_S`) × (⌈Propose calls / llm_concurrency⌉ + the other calls, which go one after the
other, :data:`OTHER_LLM_CALLS`).  An experiment on W workers (cores) takes max(core-hours / W, the
longest chain of runs: a 10×10 transfer run after its 5×5 source).

Calibration: the measured constants below are read from ``calibration.json`` next to this module,
which ``python bench/run.py calibrate`` writes from the benchmark rows under ``bench/data`` (each
constant there names its rows, the rule that gave the value, and the rows' CPUs, times and commits);
recalibrate by adding rows and rerunning that step, not by editing numbers here.  This module keeps
the formula and what each constant means.

A PPO training step costs ``TRAIN_SIM_S_PER_STEP × PHYSICS_GAIN + ENV_SIDE_S_PER_STEP +
LEARNER_S_PER_STEP`` (the simulator, then the fast loop's env side and learner; the stock build's simulator: × its
``PATCHED_SPEEDUP``, and its env side ``ENV_SIDE_PY_S_PER_STEP``; a task without a training floor:
``1 / sim speed − UPSTREAM_STEP_PY_S``); an evaluation episode step the simulator and the env side.  With
``cores_per_eval`` c the training envs' part (simulator and env side) is spread over ``min(c, n_envs)``
cores and the learner is not (``ppo_envs.py``); the spread part takes :data:`LOCKSTEP_SHARE` longer
than its share (the lock-step barrier, the transport), and the learner's wall changes by
:data:`MULTI_LEARNER_S_PER_STEP` (its sends, less the critic half of each update that a long run
moves to a helper, ``ppo_critic.py``), both measured on 2 cores:
:meth:`EvalCost.wall_s`.  An evaluation holds its c
cores for that whole wall, so the experiment's wall on W cores spreads c × wall per evaluation.
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autorobotist.tasks.registry import TASKS

_CALIBRATION = json.loads(Path(__file__).with_name("calibration.json").read_text(encoding="utf-8"))["constants"]


def _measured(name: str) -> Any:
    return _CALIBRATION[name]["value"]


def _per_task(name: str) -> dict[str, tuple[float, float]]:
    return {task: (float(v[0]), float(v[1])) for task, v in _measured(name).items()}


def _pair(name: str) -> tuple[float, float]:
    v = _measured(name)
    return float(v[0]), float(v[1])


SIM_STEPS_PER_S: dict[str, tuple[float, float]] = _per_task("SIM_STEPS_PER_S")
"""Median env steps per second on one core with the stock simulator (EvoGym's env step: C++ simulation and
its Python ``step``), (5×5, 10×10), on the reference machine (``bench/bench_sim.py``)."""
PATCHED_SPEEDUP: dict[str, tuple[float, float]] = _per_task("PATCHED_SPEEDUP")
"""Patched / stock simulation speed, (5×5, 10×10): the median per-body ratio of both builds side by side
(``bench/bench_sim.py``)."""
REFERENCE_MACHINE = "2-CPU Intel Xeon (bench/RESULTS.md, simulator speed)"
UPSTREAM_STEP_PY_S: dict[str, tuple[float, float]] = _per_task("UPSTREAM_STEP_PY_S")
"""Seconds per step of Python in EvoGym's env step through gymnasium's wrappers (what
:data:`SIM_STEPS_PER_S` includes beyond the C++ simulator), (5×5, 10×10): the reference loop's env step
less the bare simulator on the same actions (``bench/bench_ppo_speed.py steps``).  The fast loop
(``tasks/fused.py``) pays the simulator plus :data:`ENV_SIDE_S_PER_STEP` instead."""
TRAIN_SIM_S_PER_STEP: dict[str, tuple[float, float]] = _per_task("TRAIN_SIM_S_PER_STEP")
"""Seconds of the patched C++ simulator per PPO training step of a median body, (5×5, 10×10), on build
``fast-static-61716f0648b9`` (the installed build: × :data:`PHYSICS_GAIN`): bare simulators replaying the
actions a PPO run took (``bench/bench_ppo_speed.py steps`` / ``marginal``), scaled to :data:`MEDIAN_VOXELS`.
Higher than :data:`SIM_STEPS_PER_S` × :data:`PATCHED_SPEEDUP` imply: uniform random actions let the
static-voxel shortcut gain more than a policy's actions do.  The stock build's training step is this × the
task's :data:`PATCHED_SPEEDUP`."""
PHYSICS_GAIN: dict[str, tuple[float, float]] = _per_task("PHYSICS_GAIN")
"""The installed patched build's training floor over that of ``fast-static-61716f0648b9`` (the build
:data:`TRAIN_SIM_S_PER_STEP` was measured on), (5×5, 10×10): ``bench/bench_ppo_speed.py floor-builds``,
each build replaying the same PPO run's actions in its own process, interleaved; good to about ±5 %.  The
stock build does not use it: :data:`PATCHED_SPEEDUP` is relative to the older build."""
ENV_SIDE_S_PER_STEP: tuple[float, float] = _pair("ENV_SIDE_S_PER_STEP")
"""The fast loop's env side per training step beyond the C++ simulator, (5×5, 10×10) (``FusedEnv`` with its
C++ half, auto-reset, the vector-env layer): ``bench/bench_ppo_speed.py learner``, the env-step clock less
the bare simulator replaying the same actions."""
ENV_SIDE_PY_S_PER_STEP: tuple[float, float] = _pair("ENV_SIDE_PY_S_PER_STEP")
"""The same env side where the simulator has no C++ half of the env step (the stock build: the fused
step's numpy pieces), (5×5, 10×10): ``bench/bench_ppo_speed.py marginal``."""
LEARNER_S_PER_STEP: dict[str, tuple[float, float]] = _per_task("LEARNER_S_PER_STEP")
"""The fast loop's learner per training step, (5×5, 10×10) (rollout policy inference, normaliser, storage,
GAE, SGD / Adam; one torch thread): ``bench/bench_ppo_speed.py learner``, the process CPU less the env-step
clock.  It varies with the task through the caches the simulator leaves it and the observation's width."""
LEARNER_S_PER_STEP_OTHER: tuple[float, float] = (statistics.median(v[0] for v in LEARNER_S_PER_STEP.values()),
                                                 statistics.median(v[1] for v in LEARNER_S_PER_STEP.values()))
"""The learner per training step of a task :data:`LEARNER_S_PER_STEP` does not list: its median over the tasks."""
LOCKSTEP_SHARE: tuple[float, float] = _pair("LOCKSTEP_SHARE")
"""On several cores, how much longer the training envs' share takes than its 1-core time / c, (5×5, 10×10):
every step waits for the slowest group and for the transport of the actions and results
(``bench/bench_ppo_speed.py learner --cores 2``).  Measured on 2 cores only: at 3 or 4 cores the barrier
waits for more groups, so the model is optimistic there."""
MULTI_LEARNER_S_PER_STEP: dict[str, tuple[float, float]] = {
    kind: (float(v[0]), float(v[1])) for kind, v in _measured("MULTI_LEARNER_S_PER_STEP").items()}
"""On several cores, the change of the learner's wall per training step, (5×5, 10×10), by learner
(``split``: the critic half of each update in the first helper, as runs of
:data:`SPLIT_LEARNER_MIN_UPDATES` updates or more do; ``whole``: shorter runs): the sends of the actions
(and the critic's messages), less the critic half's SGD where it moved.  The same rows as
:data:`LOCKSTEP_SHARE`."""
SPLIT_LEARNER_MIN_UPDATES = 256
"""``ppo.SPLIT_LEARNER_MIN_UPDATES`` (tested equal; not imported, so that a dry-run needs no torch)."""
MEDIAN_VOXELS: dict[int, int] = {int(n): int(v) for n, v in _measured("MEDIAN_VOXELS").items()}
"""Voxels of the median random feasible body (``sample_body``), by grid side: the bodies the simulator
speeds were measured on.  The slowest body of a generation is taken as the full grid (n² voxels)."""
LLM_LATENCY_S = 30.0
"""Default per-call latency of a language-model backend in the dry-run's wall time (``--llm-latency``):
a stated assumption, not a measurement (a long JSON answer of a large model)."""
OTHER_LLM_CALLS: dict[int, float] = {int(n): float(v) for n, v in _measured("OTHER_LLM_CALLS").items()}
"""LLM calls per generation besides Propose (attribute, add, diagnose, merge, re-attribution), by grid
side: ``bench/bench_agent.py``'s calls per generation (offline backend) less the Propose calls."""
PAPER_STEPS = 512_000
UNKNOWN_PROTOCOL_S = 10.0


@dataclass(frozen=True)
class EvalCost:
    """Estimated core-seconds of one evaluation and how the number was obtained."""

    seconds: float
    env_steps: int
    basis: str
    guess: bool = False
    sim_s: float = 0.0
    """The part of ``seconds`` spent in env steps (it grows with the body's voxels)."""
    size: int = 5
    """Grid side n."""
    parallel_s: float = 0.0
    """The part of ``seconds`` that cores per evaluation spread: the training envs' steps (simulator
    and env side); 0 for protocols that use one core."""
    parallel_sim_s: float = 0.0
    """The simulation part of ``parallel_s``."""
    groups: int = 1
    """The most cores that part can use (PPO: ``n_envs``)."""
    lockstep: float = 0.0
    """On several cores the spread part takes ``(1 + lockstep) ×`` its share (PPO: :data:`LOCKSTEP_SHARE`)."""
    several_s: float = 0.0
    """Wall seconds the rest adds on several cores (PPO: training steps ×
    :data:`MULTI_LEARNER_S_PER_STEP`; negative where the critic half moves to a helper)."""

    def _scale(self) -> float:
        median = MEDIAN_VOXELS.get(self.size, max(1, round(0.66 * self.size**2)))
        return self.size**2 / median

    @property
    def slowest_s(self) -> float:
        """Core-seconds of the costliest body of a generation: a full n×n grid, whose simulation part
        is n² / :data:`MEDIAN_VOXELS` times that of the median body the speeds were measured on."""
        return self.seconds + self.sim_s * (self._scale() - 1.0)

    def wall_s(self, cores: int = 1, slowest: bool = False) -> float:
        """Wall seconds of the evaluation (``slowest``: of the costliest body) on ``cores`` cores: the
        parallel part spread over ``min(cores, groups)`` (times ``1 +`` :attr:`lockstep` where that is more
        than one core), the rest on one core (plus :attr:`several_s` where the part is spread)."""
        if cores < 1:
            raise ValueError(f"cores per evaluation must be >= 1, got {cores}")
        k = self._scale() - 1.0 if slowest else 0.0
        total = self.seconds + self.sim_s * k
        parallel = self.parallel_s + self.parallel_sim_s * k
        spread = min(cores, max(1, self.groups))
        if spread == 1:
            return total
        return total - parallel + parallel / spread * (1.0 + self.lockstep) + self.several_s


def _sps(task: str, size: int, simulator: str) -> float:
    five, ten = SIM_STEPS_PER_S.get(task, (500.0, 330.0))
    sps = five if size <= 5 else ten
    if simulator != "stock":
        up5, up10 = PATCHED_SPEEDUP.get(task, (1.0, 1.0))
        sps *= up5 if size <= 5 else up10
    return sps


def _train_sim_s(task: str, size: int, simulator: str, sps: float) -> float:
    """C++ simulator seconds per PPO training step of a median body (:data:`TRAIN_SIM_S_PER_STEP`; a task
    without a measurement: the env step of :data:`SIM_STEPS_PER_S` less its Python part)."""
    k = 0 if size <= 5 else 1
    if task in TRAIN_SIM_S_PER_STEP:
        floor = TRAIN_SIM_S_PER_STEP[task][k]
        if simulator == "stock":
            return floor * PATCHED_SPEEDUP.get(task, (1.0, 1.0))[k]
        return floor * PHYSICS_GAIN.get(task, (1.0, 1.0))[k]
    return max(0.2 / sps, 1.0 / sps - UPSTREAM_STEP_PY_S.get(task, (0.0, 0.0))[k])


def screened_cost(rung: EvalCost, full: EvalCost, share: float, rung_share: float = 1.0) -> EvalCost:
    """One body of a rung-screened run: ``rung_share`` of a rung evaluation plus ``share`` of a full one (the
    expected body: the shares of :func:`screened_shares`; a promoted one, the generation's critical path: 1 and 1)."""
    def mix(a: float, b: float) -> float:
        return rung_share * a + share * b

    return dataclasses.replace(
        full, seconds=mix(rung.seconds, full.seconds), env_steps=round(mix(rung.env_steps, full.env_steps)),
        basis=f"rung screen: {rung_share:.3g} × ({rung.basis}), then {share:.3g} × ({full.basis})",
        guess=rung.guess or full.guess, sim_s=mix(rung.sim_s, full.sim_s),
        parallel_s=mix(rung.parallel_s, full.parallel_s), parallel_sim_s=mix(rung.parallel_sim_s, full.parallel_sim_s),
        several_s=mix(rung.several_s, full.several_s))


def screened_shares(sizes: list[int], keep: int) -> tuple[float, float]:
    """``(rung share, full share)`` per body of a screened run whose generations hold ``sizes`` bodies, shape
    (G,): a generation of more than ``keep`` bodies trains each to the rung and ``keep`` of them fully, a
    smaller one trains each fully (every body would be promoted)."""
    total = sum(sizes)
    if total == 0:
        return 0.0, 0.0
    return (sum(n for n in sizes if n > keep) / total, sum(min(n, keep) for n in sizes) / total)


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
                        f"open-loop: {steps:,} env steps at {sps:.0f} steps/s ({simulator} simulator)",
                        sim_s=steps / sps, size=size)
    if protocol in ("paper", "paper-decay", "ppo-short"):
        n_steps = int(params.get("n_envs", 4)) * int(params.get("n_steps", 128))
        total = int(params.get("total_timesteps", PAPER_STEPS))
        last = math.ceil(total / max(1, n_steps))  # updates j = 0 .. last (EvoGym 1.0's termination)
        updates = last + 1
        total = updates * n_steps
        n_eval = max(1, last // max(1, int(params.get("eval_interval", 50))))
        eval_steps = n_eval * episode
        k = 0 if size <= 5 else 1
        floor = _train_sim_s(task, size, simulator, sps)  # the C++ simulator per training step
        train_sim = total * floor
        eval_sim = eval_steps * floor  # the deterministic policy's episodes: the same simulator ...
        side = (ENV_SIDE_PY_S_PER_STEP if simulator == "stock" else ENV_SIDE_S_PER_STEP)[k]  # no C++ half in stock
        env_side = (total + eval_steps) * side  # ... and the same fused env step
        train_env_side = total * side  # the part cores per evaluation spread, with train_sim
        learner_step = LEARNER_S_PER_STEP.get(task, LEARNER_S_PER_STEP_OTHER)[k]
        learner = total * learner_step
        seconds = train_sim + eval_sim + env_side + learner
        return EvalCost(seconds, total + eval_steps,
                        f"{protocol}: {total:,} training steps at {1e3 * floor:.2f} ms in the simulator "
                        f"({simulator} simulator) + {side * 1e3:.3f} ms env side + "
                        f"{learner_step * 1e3:.3f} ms learner + {n_eval} eval episodes",
                        sim_s=train_sim + eval_sim, size=size, parallel_s=train_sim + train_env_side,
                        parallel_sim_s=train_sim, groups=int(params.get("n_envs", 4)),
                        lockstep=LOCKSTEP_SHARE[k], several_s=total * MULTI_LEARNER_S_PER_STEP[
                            "split" if updates >= SPLIT_LEARNER_MIN_UPDATES else "whole"][k])
    return EvalCost(UNKNOWN_PROTOCOL_S, 0, f"{protocol}: unknown cost, assumed {UNKNOWN_PROTOCOL_S:g} s", True)


def llm_phase_s(latency_s: float, propose_calls: int, concurrency: int, other_calls: float) -> float:
    """Wall seconds of one generation's LLM calls: ⌈Propose calls / concurrency⌉ rounds of concurrent
    calls, then the other calls one after the other, each taking ``latency_s``."""
    if propose_calls < 0 or concurrency < 1 or latency_s < 0 or other_calls < 0:
        raise ValueError(f"llm_phase_s needs propose_calls >= 0, concurrency >= 1, latency >= 0 and other "
                         f"calls >= 0, got {propose_calls}, {concurrency}, {latency_s}, {other_calls}")
    return latency_s * (math.ceil(propose_calls / concurrency) + other_calls)


@dataclass(frozen=True)
class RunPath:
    """A run's critical path: its generations one after the other."""

    generations: int
    body_s: float
    """Wall seconds of the slowest body of a generation (on the experiment's cores per evaluation)."""
    llm_s: float
    """Wall seconds of a generation's LLM phase (0 without a language model)."""
    confirm_s: float = 0.0
    """Wall seconds of its confirmation after the search (one batch: its slowest body; 0 without one)."""

    @property
    def seconds(self) -> float:
        return self.generations * (self.body_s + self.llm_s) + self.confirm_s


def run_path(generations: int, slowest_body_s: float, llm_s: float = 0.0, confirm_s: float = 0.0) -> RunPath:
    """The critical path of a run of ``generations`` generations: each waits for its slowest body
    (``slowest_body_s`` wall seconds, :meth:`EvalCost.wall_s`) and then for its LLM phase; then its
    confirmation (``confirm_s``: its confirm evaluations run at once, so the slowest of them)."""
    if generations < 0:
        raise ValueError(f"run_path needs generations >= 0, got {generations}")
    return RunPath(generations, slowest_body_s, llm_s, confirm_s)


def experiment_wall_s(core_s: float, workers: int, critical_s: float) -> float:
    """Wall seconds of an experiment on ``workers`` cores: the work spread over them, but never less
    than its longest chain of generations."""
    return max(core_s / max(1, workers), critical_s)


def format_duration(seconds: float) -> str:
    """``"42 s"``, ``"12.5 min"``, ``"3.2 h"``, ``"4.1 days"``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.1f} min"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"
