"""Speed of the ``paper`` PPO evaluation: the reference loop vs the fast loop vs the C++ floor.

Sub-commands (results appended to ``bench/data/ppo-speed.jsonl``, one JSON line per measurement):

- ``steps``: per task at 5×5 and 10×10, one seeded random body per task and size: training CPU
  µs per env step of :func:`~autorobotist.evaluation.protocols.ppo_reference.train_reference`
  ("today", the reference loop) and of :func:`~autorobotist.evaluation.protocols.ppo.train`
  ("new"), interleaved (reference, new, reference, new), ``--updates`` updates each; both must give
  the same curve and policy bytes (checked, recorded).  The floor: the same actions (recorded from
  the new run) replayed through bare simulators, ``set_action`` + ``step`` only, timed the same way.
- ``learner``: per task and size, the fast loop's learner, env steps, env side (beyond the floor) and
  total per training step as medians over one run's updates (process CPU and the env-step clock read at
  every update's start; the floor from a second run of the same seed, which takes the same actions,
  replayed in chunks of one update's steps): the cost model's ``LEARNER_S_PER_STEP`` and
  ``ENV_SIDE_S_PER_STEP``.  ``--cores 2`` times the same on two cores (walls).
- ``cores``: the same training on 1 and on ``--cores`` cores per evaluation (the learner whole and split,
  or ``--learners`` one of them), the variants in turn each repeat, each after an untimed run that leaves
  its helpers kept: walls, best of the repeats and each repeat's ratio; ``--eval-interval 50`` adds the
  paper's evaluation episodes.
- ``full``: one whole ``paper`` evaluation (1001 updates) of the sample biped and of a random body,
  reference vs new (CPU minutes, fitness; must be equal), and the new loop with
  ``--cores`` cores per evaluation (wall).
- ``interleaved``: whole trainings of several variants (a commit's ``ppo.py`` and ``ppo_envs.py``, or this
  checkout's, on 1 or more cores per evaluation) in one process, update by update: each variant runs one update, then
  hands over to the next, so a slow spell of the machine falls on every variant alike.  The wall of a
  variant is the sum of its own turns; the fitnesses and policy bytes must be equal (checked, recorded).
  ``--warm``: a variant on several cores first runs a 2-update training, untimed, as a worker's earlier
  evaluation, so its helpers are the ones its process kept (where its code keeps them).
- ``halves``: per task and size, the env step of :class:`~autorobotist.tasks.fused.FusedEnv` with its C++
  half, with its numpy pieces (``AUTOROBOTIST_FUSED_STEP=python``) and the bare simulator
  (``set_action`` + ``step``), on the same recorded actions, interleaved in chunks of steps; µs per step,
  the median chunk (robust to this VM's slow spells); the two halves' observations and rewards must be
  equal bit for bit (checked, recorded).
- ``values``: one update's rollout critic values, one call per step vs the steps per call that
  ``ppo.rollout_value_steps`` allows on the machine (ms, identical bits checked).
- ``profile``: where a new training step's time goes at 10×10 (cProfile of a short run; top entries).
- ``report``: (re)write the section ``## PPO evaluation speed (bench/bench_ppo_speed.py)`` of
  bench/RESULTS.md from the data file.

Process CPU time (``time.process_time``) of the training call is the cost; the machine's load is
recorded with every line (``os.getloadavg``), since other work on a 2-core machine slows both variants.

Rows are in the shared format (``bench/_results.make_row``): ``what`` is the sub-command's kind of
measurement (``steps``, ``learner``, ...), ``params`` the settings :data:`PARAMS` names for that kind,
``figures`` the rest of what it measured; ``cpu`` is :func:`cpu_model`, ``load`` the 1-minute load average
(``load_5_15``: the 5- and 15-minute ones), and ``source`` / ``note`` where a row has them stay next to
those fields.
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

warnings.filterwarnings("ignore", category=UserWarning)
warnings.filterwarnings("ignore", category=DeprecationWarning)


from _results import append_row, flat_row, make_row, read_jsonl  # noqa: E402  (the shared row format)
from calibrate import learner_calibration  # noqa: E402  (the cost model's derivation, bench/calibrate.py)

from autorobotist.design import sample_body  # noqa: E402
from autorobotist.design.body import Body  # noqa: E402
from autorobotist.design.samples import sample  # noqa: E402
from autorobotist.evaluation.protocols import ppo as fast  # noqa: E402
from autorobotist.evaluation.protocols.ppo import Clock, PPOConfig, ShortPPOConfig  # noqa: E402
from autorobotist.evaluation.protocols.ppo_reference import train_reference  # noqa: E402
from autorobotist.tasks.registry import TASKS  # noqa: E402

ROOT = Path(__file__).resolve().parent
DATA = ROOT / "data" / "ppo-speed.jsonl"
RESULTS_MD = ROOT / "RESULTS.md"
TRANSPORT = "raw bytes, non-blocking reads before block"
"""The step transport a ``cores`` row measured (``ppo_channel``; rows up to commit 93555bd say "raw bytes,
poll before block", also where their ``code`` is f7d90fb or later, whose reads no longer poll)."""
SECTION = "## PPO evaluation speed (bench/bench_ppo_speed.py)"
BODY_SEED = 2026


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


@functools.cache
def cpu_model() -> str:
    """The CPU's model name and torch's CPU capability, as evaluation records name it (``details.cpu``): a
    fitness repeats bit for bit only on the same kind of CPU (docs/protocols.md)."""
    import torch  # noqa: F401  (cpu_kind names torch's capability once torch is loaded)

    from autorobotist.evaluation.protocols.base import cpu_kind

    return cpu_kind()


@functools.cache
def _commit() -> str:
    """The checkout's short commit, ``+`` when its code (``src``, ``bench`` but its data) has uncommitted
    changes (``?`` outside git)."""
    import subprocess

    try:
        sha = _rev_commit("HEAD")
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "src", "bench",
                                ":(exclude)bench/data", ":(exclude)bench/RESULTS.md"], cwd=ROOT.parent,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"
    return sha + ("+" if dirty else "")


PARAMS: dict[str, tuple[str, ...]] = {
    "steps": ("task", "size", "body", "voxels", "updates", "steps"),
    "marginal": ("task", "size", "body", "voxels", "updates"),
    "learner": ("task", "size", "body", "body_name", "voxels", "updates", "cores", "split_learner"),
    "full": ("body", "variant", "code"),
    "cores": ("task", "size", "body", "updates", "cores", "transport", "learner", "eval_interval", "helpers",
              "code"),
    "interleaved": ("task", "size", "body", "updates", "warm"),
    "values": ("task", "size", "obs_dim", "steps_per_call"),
    "halves": ("task", "size", "body", "chunk", "chunks"),
    "floor_builds": ("task", "size", "body", "updates", "old_build", "new_build"),
    "native_profile": ("task", "size", "updates", "delay_s", "simulator"),
    "profile": ("task", "size", "updates"),
}
"""Per kind of measurement (a row's ``what``), the fields of a measurement that are its ``params``; the
others are its ``figures``."""
STAMP = ("kind", "commit", "cpu", "load", "when")
"""A measurement's own fields that become the shared row's ``what``, ``commit``, ``cpu``, ``load``, ``time``."""
EXTRA = ("source", "note")
"""A measurement's fields that stay next to the shared ones: where a row's figures were read, a remark."""


def split_fields(fields: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """A measurement's fields (``kind`` and what it measured) as (params, figures, extra) of a shared row, in
    their order; the stamp fields (:data:`STAMP`) in none of them."""
    keys = PARAMS.get(fields["kind"], ())
    rest = [k for k in fields if k not in STAMP]
    return ({k: fields[k] for k in rest if k in keys},
            {k: fields[k] for k in rest if k not in keys and k not in EXTRA},
            {k: fields[k] for k in rest if k in EXTRA})


def append(fields: dict[str, Any]) -> dict[str, Any]:
    """Append one measurement (``kind`` and its fields) to the data file as a shared-format row: the commit
    (the caller's ``commit``, else :func:`_commit`), :func:`cpu_model`, the load averages and the time now;
    returns the row."""
    params, figures, extra = split_fields(fields)
    one, five, fifteen = (round(x, 2) for x in os.getloadavg())
    row = make_row(fields["kind"], params, figures, commit=fields.get("commit") or _commit(), cpu=cpu_model(),
                   load=one, load_5_15=[five, fifteen], **extra)
    return append_row(DATA, row)


def bench_body(task: str, size: int) -> Body:
    """The seeded random body of a task and size (the same in every run of this benchmark)."""
    names = sorted(TASKS)
    rng = np.random.default_rng([BODY_SEED, names.index(task), size])
    return sample_body(size, rng)


def _recording_train(cfg: PPOConfig, body: Body, task: str, size: int, seed: int) -> tuple[Any, float, list]:
    """The fast loop with every training env's actions recorded: (result, CPU s, per-env ops)."""
    from autorobotist.tasks.fused import FusedEnv

    ops: dict[int, list] = {}
    order: list[int] = []
    orig_step, orig_reset = FusedEnv.step, FusedEnv.reset

    def step(self: FusedEnv, action: np.ndarray) -> Any:
        if id(self) in ops:
            ops[id(self)].append(np.clip(np.asarray(action, np.float64) + self.offset, self.low, self.high))
        return orig_step(self, action)

    def reset(self: FusedEnv, seed: int | None = None) -> Any:
        if id(self) not in ops and len(order) < cfg.n_envs:
            ops[id(self)] = []
            order.append(id(self))
        elif id(self) in ops:
            ops[id(self)].append(None)
        return orig_reset(self, seed)

    FusedEnv.step, FusedEnv.reset = step, reset  # type: ignore[method-assign]
    sim = Clock()
    try:
        t0 = time.process_time()
        result = fast.train(cfg, body, task, size, 0, sim, Clock())
        cpu = time.process_time() - t0
    finally:
        FusedEnv.step, FusedEnv.reset = orig_step, orig_reset  # type: ignore[method-assign]
    result.sim_cpu = sim.cpu  # the training envs' step/reset calls (simulator + the Python step)
    return result, cpu, [ops[k] for k in order]


def _replay(task: str, size: int, body: Body, env_ops: list[list], chunk: int | None = None) -> list[tuple[float, int]]:
    """Replay the recorded actions (``None``: a reset) with ``set_action`` + ``step`` on a bare simulator per
    env: ``(CPU seconds, steps)`` of each env's whole sequence, or with ``chunk`` of each run of ``chunk``
    steps (a reset inside its chunk; an env's last, shorter run left out)."""
    from autorobotist.tasks.envs import make_env

    out = []
    for seq in env_ops:
        env = make_env(task, size, body)
        sim = env.unwrapped._sim
        sim.reset()
        steps, t0 = 0, time.process_time()
        for a in seq:
            if a is None:
                sim.reset()
                continue
            sim.set_action("robot", a)
            sim.step()
            steps += 1
            if steps == chunk:
                out.append((time.process_time() - t0, steps))
                steps, t0 = 0, time.process_time()
        if chunk is None:
            out.append((time.process_time() - t0, steps))
        env.close()
    return out


def floor_seconds(task: str, size: int, body: Body, env_ops: list[list]) -> tuple[float, int]:
    """CPU seconds of ``set_action`` + ``step`` for the recorded actions on bare simulators, and the steps."""
    runs = _replay(task, size, body, env_ops)
    return sum(t for t, _ in runs), sum(n for _, n in runs)


def floor_chunks(task: str, size: int, body: Body, env_ops: list[list], chunk: int) -> list[float]:
    """:func:`floor_seconds` in chunks: µs per step of each run of ``chunk`` recorded steps of one env."""
    return [1e6 * t / n for t, n in _replay(task, size, body, env_ops, chunk)]


def cmd_steps(args: argparse.Namespace) -> None:
    tasks = args.tasks or list(TASKS)
    cfg = ShortPPOConfig(total_timesteps=512 * args.updates, eval_interval=10 ** 6)
    for size in args.sizes:
        for task in tasks:
            body = bench_body(task, size)
            cpu_ref, cpu_new, sim_new, sim_ref = [], [], [], []
            same = True
            env_ops: list = []
            for _ in range(args.repeats):
                t0 = time.process_time()
                ref_sim = Clock()
                r_ref = train_reference(cfg, body, task, size, 0, ref_sim, Clock())
                cpu_ref.append(time.process_time() - t0)
                sim_ref.append(ref_sim.cpu)
                r_new, cpu, env_ops = _recording_train(cfg, body, task, size, 0)
                cpu_new.append(cpu)
                sim_new.append(r_new.sim_cpu)
                same &= r_ref.curve == r_new.curve and r_ref.policy == r_new.policy
            floor_s, floor_steps = floor_seconds(task, size, body, env_ops)
            steps = cfg.n_updates * cfg.steps_per_update
            row = {"kind": "steps", "task": task, "size": size, "body": body.hash, "updates": cfg.n_updates,
                   "steps": steps, "identical": bool(same),
                   "ref_us": 1e6 * min(cpu_ref) / steps, "new_us": 1e6 * min(cpu_new) / steps,
                   "floor_us": 1e6 * floor_s / floor_steps,
                   "env_us": 1e6 * sim_new[cpu_new.index(min(cpu_new))] / steps,
                   "ref_env_us": 1e6 * sim_ref[cpu_ref.index(min(cpu_ref))] / steps,
                   "voxels": int(np.count_nonzero(body.grid))}
            row["speedup"] = row["ref_us"] / row["new_us"]
            row["ref_ratio"] = row["ref_us"] / row["floor_us"]
            row["new_ratio"] = row["new_us"] / row["floor_us"]
            row["env_side_us"] = row["env_us"] - row["floor_us"]  # the Python step around the simulator
            row["learner_us"] = row["new_us"] - row["env_us"]  # inference, normaliser, SGD, evaluation
            row["floor_fraction"] = row["floor_us"] / row["ref_env_us"]  # C++ share of EvoGym's wrapped step
            append(row)
            log(f"{task} {size}x{size}: today {row['ref_us']:.0f} µs/step, new {row['new_us']:.0f}, "
                f"floor {row['floor_us']:.0f}; ×{row['speedup']:.2f}; new/floor {row['new_ratio']:.2f} "
                f"(today {row['ref_ratio']:.2f}); identical={same}")


def cmd_marginal(args: argparse.Namespace) -> None:
    """Per-step costs as the difference of two budgets (so env creation and the final evaluation episode
    cancel): reference vs new, interleaved; the new loop's env-step and evaluation clocks split it."""
    lo, hi = args.lo, args.hi
    for size in args.sizes:
        for task in args.tasks or list(TASKS):
            body = bench_body(task, size)
            cpu: dict[tuple[str, int], float] = {}
            env: dict[int, float] = {}
            ref_env: dict[int, float] = {}
            ops: list = []
            for u in (lo, hi):
                cfg = ShortPPOConfig(total_timesteps=512 * u, eval_interval=10 ** 6)
                t0 = time.process_time()
                ref_sim = Clock()
                train_reference(cfg, body, task, size, 0, ref_sim, Clock())
                cpu[("ref", u)] = time.process_time() - t0
                ref_env[u] = ref_sim.cpu
                r_new, c, env_ops = _recording_train(cfg, body, task, size, 0)
                cpu[("new", u)] = c
                env[u] = r_new.sim_cpu
                ops = env_ops
            steps = 512 * (hi - lo)
            floor_s, floor_steps = floor_seconds(task, size, body, ops)
            row = {"kind": "marginal", "task": task, "size": size, "body": body.hash, "updates": [lo + 1, hi + 1],
                   "voxels": int(np.count_nonzero(body.grid)),
                   "ref_us": 1e6 * (cpu[("ref", hi)] - cpu[("ref", lo)]) / steps,
                   "new_us": 1e6 * (cpu[("new", hi)] - cpu[("new", lo)]) / steps,
                   "env_us": 1e6 * (env[hi] - env[lo]) / steps,
                   "ref_env_us": 1e6 * (ref_env[hi] - ref_env[lo]) / steps,
                   "floor_us": 1e6 * floor_s / floor_steps}
            row["speedup"] = row["ref_us"] / row["new_us"]
            row["new_ratio"] = row["new_us"] / row["floor_us"]
            row["ref_ratio"] = row["ref_us"] / row["floor_us"]
            row["env_side_us"] = row["env_us"] - row["floor_us"]
            row["learner_us"] = row["new_us"] - row["env_us"]
            append(row)
            log(f"{task} {size}x{size} marginal: today {row['ref_us']:.0f} µs/step, new {row['new_us']:.0f} "
                f"(env side {row['env_side_us']:.0f}, learner {row['learner_us']:.0f}), floor {row['floor_us']:.0f}; "
                f"×{row['speedup']:.2f}; new/floor {row['new_ratio']:.2f} (today {row['ref_ratio']:.2f})")


def _update_marks(cfg: PPOConfig, sim: Clock) -> tuple[PPOConfig, list[tuple[float, float, float, float]]]:
    """``cfg`` with its ``learning_rate_at`` wrapped to record, at the start of every update, the process CPU,
    the wall and ``sim``'s CPU and wall: ``(cfg, marks)``, one mark per update started."""
    marks: list[tuple[float, float, float, float]] = []

    def learning_rate_at(j: int, _real: Any = cfg.learning_rate_at) -> float:
        marks.append((time.process_time(), time.perf_counter(), sim.cpu, sim.seconds))
        return _real(j)

    object.__setattr__(cfg, "learning_rate_at", learning_rate_at)
    return cfg, marks


def cmd_learner(args: argparse.Namespace) -> None:
    """The fast loop's learner and env side per training step, as medians over a run's updates: between two
    updates' starts, the process CPU less the training envs' (the env-step clock) is the learner's (rollout
    inference, normaliser, storage, GAE, SGD / Adam), 512 env steps' worth; the env-step clock less the
    simulator alone on the same actions (a second, recording run of the same seed takes the same actions,
    replayed on bare simulators in chunks of one update's steps per env) is the env side.  A median over tens
    of updates of one run is robust to this VM's slow spells, which the difference of two runs' totals
    (``marginal``) is not; start-up and the final evaluation episode fall outside every update, so they need
    no differencing.  One core, one torch thread; no evaluation episode during the timed updates
    (``eval_interval`` beyond the run)."""
    import torch

    torch.set_num_threads(1)

    def budget() -> PPOConfig:  # the timed run's and the recording run's (each wraps or patches its own)
        return ShortPPOConfig(total_timesteps=512 * args.updates, eval_interval=10 ** 6)

    for size in args.sizes:
        for task in args.tasks or list(TASKS):
            body = sample(args.body) if args.body else bench_body(task, size)
            sim = Clock()
            cfg, marks = _update_marks(budget(), sim)
            split = cfg.n_updates >= fast.SPLIT_LEARNER_MIN_UPDATES if args.split is None else args.split == "split"
            result = fast.train(cfg, body, task, size, 0, sim, Clock(), cores=args.cores, split_learner=split)
            split = split and args.cores > 1
            # per update (µs per env step): the marks' columns (process CPU, wall, env-step CPU, env-step wall)
            cpu, wall, env, env_wall = (1e6 * np.diff(np.array(marks[args.skip:]), axis=0) / cfg.steps_per_update).T
            learner, total, learner_wall = cpu - env, cpu, wall - env_wall
            recorded, _, ops = _recording_train(budget(), body, task, size, 0)
            floor = floor_chunks(task, size, body, [seq[args.skip * cfg.n_steps:] for seq in ops], cfg.n_steps)

            def q(xs: np.ndarray | list[float], f: float) -> float:
                return float(np.quantile(xs, f))

            row = {"kind": "learner", "task": task, "size": size, "body": body.hash, "body_name": args.body or "random",
                   "voxels": int(np.count_nonzero(body.grid)), "updates": len(total), "cores": args.cores,
                   "split_learner": split,
                   "learner_wall_us": q(learner_wall, 0.5), "env_wall_us": q(env_wall, 0.5), "wall_us": q(wall, 0.5),
                   "wall_mean_us": float(np.mean(wall)), "total_mean_us": float(np.mean(total)),
                   "learner_us": q(learner, 0.5), "learner_q1_us": q(learner, 0.25), "learner_q3_us": q(learner, 0.75),
                   "env_us": q(env, 0.5), "total_us": q(total, 0.5), "floor_us": q(floor, 0.5),
                   "same_run": result.curve == recorded.curve and result.policy == recorded.policy}
            # on one core the env steps are all the envs' and the total the whole process's; on several they are
            # this process's share only, so neither compares with the floor
            one = args.cores == 1
            row["env_side_us"] = row["env_us"] - row["floor_us"] if one else None
            row["new_ratio"] = row["total_us"] / row["floor_us"] if one else None
            append(row)
            vs_floor = (f"env side {row['env_side_us']:.0f}), total {row['total_us']:.0f} (×{row['new_ratio']:.2f} "
                        f"the floor)" if one else f"this process's share), total {row['total_us']:.0f}")
            log(f"{task} {size}x{size} per update: learner {row['learner_us']:.1f} µs/step (quartiles "
                f"{row['learner_q1_us']:.1f}–{row['learner_q3_us']:.1f}), env steps {row['env_us']:.0f} (floor "
                f"{row['floor_us']:.0f}, {vs_floor}; wall: learner {row['learner_wall_us']:.1f}, env steps "
                f"{row['env_wall_us']:.0f}, total {row['wall_us']:.0f} (mean {row['wall_mean_us']:.0f}); "
                f"{args.cores} core(s)"
                f"{' (split learner)' if split else ''}, median of {len(total)} "
                f"updates; recording run the same: {row['same_run']}")


def cmd_full(args: argparse.Namespace) -> None:
    from autorobotist.evaluation.protocols import make_protocol

    bodies = {"biped": sample("biped"), "random": bench_body("Walker-v0", 5)}
    for name in args.bodies:
        body = bodies[name]
        variants = ["reference", "new"] + [f"new-{c}cores" for c in args.cores if c > 1]
        for variant in [v for v in variants if args.variants is None or v in args.variants]:
            t0, w0 = time.process_time(), time.perf_counter()
            if variant == "reference":
                res = train_reference(PPOConfig(), body, "Walker-v0", 5, 0, Clock(), Clock())
                fitness = max(c[1] for c in res.curve)
                curve = res.curve
            else:
                cores = int(variant.split("-")[1].removesuffix("cores")) if "cores" in variant else 1
                protocol = make_protocol("paper")
                protocol.cores = cores  # an execution setting, as the worker sets it from EvalJob.cores
                out = protocol.evaluate(body, "Walker-v0", 5, 0)
                fitness, curve = out.fitness, out.details["eval_curve"]
            cpu, wall = time.process_time() - t0, time.perf_counter() - w0
            from autorobotist.evaluation.simulator import simulator_build

            code = ("reference loop" if variant == "reference" else "fast loop" if "cores" not in variant
                    else "fast loop, critic half in the helper")
            append({"kind": "full", "body": name, "variant": variant, "cpu_min": cpu / 60, "wall_min": wall / 60,
                    "fitness": fitness, "curve": curve,
                    "code": f"{code}; commit {_commit()}; simulator {simulator_build()}"})
            log(f"{name} {variant}: fitness {fitness!r}, CPU {cpu / 60:.2f} min, wall {wall / 60:.2f} min")


def cmd_cores(args: argparse.Namespace) -> None:
    """Wall time of the same training on 1 and on ``c`` cores per evaluation, the learner whole in the first
    process and split (its critic half in the first helper), interleaved; identical results checked.  Each
    variant runs once untimed first, so its timed runs find their helpers kept (``ppo_envs``), as every
    evaluation of a pool worker but its first does, so a helper's start-up is not in the walls."""
    cfg = ShortPPOConfig(total_timesteps=512 * args.updates, eval_interval=args.eval_interval)
    for spec in args.bodies:
        name, task, size_s = spec.split(":")
        size = int(size_s)
        body = sample(name) if name != "random" else bench_body(task, size)
        variants = [(1, False)] + [(c, split) for c in args.cores for split in (False, True)
                                   if args.learners in ("both", "split" if split else "whole")]
        for c, split in variants:  # imports, first-call set-up and the helpers' start, outside the clock:
            fast.train(ShortPPOConfig(total_timesteps=512, eval_interval=10 ** 6), body, task, size, 0,
                       Clock(), Clock(), cores=c, split_learner=split)  # kept, as for a worker's evaluations
        walls: dict[tuple[int, bool], list[float]] = {v: [] for v in variants}
        learner: dict[tuple[int, bool], list[float]] = {v: [] for v in variants}
        results: dict[tuple[int, bool], Any] = {}
        for _ in range(args.repeats):
            for c, split in variants:
                sim, ev = Clock(), Clock()
                w0 = time.perf_counter()
                results[c, split] = fast.train(cfg, body, task, size, 0, sim, ev, cores=c, split_learner=split)
                walls[c, split].append(time.perf_counter() - w0)
                learner[c, split].append(walls[c, split][-1] - sim.seconds - ev.seconds)
        same = all(r.curve == results[1, False].curve and r.policy == results[1, False].policy
                   for r in results.values())
        for c, split in variants[1:]:
            how = "critic half in the helper" if split else "all in the first process"
            row = {"kind": "cores", "transport": TRANSPORT, "learner": how, "task": task,
                   "size": size, "body": name, "updates": cfg.n_updates, "cores": c, "wall_1": walls[1, False],
                   "wall_c": walls[c, split], "ratio_min": min(walls[c, split]) / min(walls[1, False]),
                   "learner_1": learner[1, False], "learner_c": learner[c, split], "identical": bool(same),
                   "eval_interval": cfg.eval_interval, "helpers": "kept from a warm-up run",
                   "code": f"commit {_commit()}"}
            append(row)
            log(f"{name} {task} {size}x{size}, {cfg.n_updates} updates: 1 core {min(walls[1, False]):.1f} s, {c} "
                f"cores ({how}) {min(walls[c, split]):.1f} s (best of {args.repeats}); ratio "
                f"{row['ratio_min']:.2f}; learner (wall outside env steps and evaluations, with start-up) "
                f"{min(learner[1, False]):.2f} s vs {min(learner[c, split]):.2f} s; identical={same}")


PROTOCOLS_PACKAGE = "autorobotist.evaluation.protocols"


def _ppo_module(rev: str) -> Any:
    """``ppo.py`` and the loop's own modules (``ppo_*.py``: env transport, critic half, normaliser, optimiser,
    policy files) at git revision ``rev`` as modules of their own (``HEAD`` of a dirty tree is not the
    working tree: pass ``working`` for this checkout's).  The revision's ``ppo_*.py`` are written to a
    temporary directory on ``PYTHONPATH``, each importing the others of the revision, so its helper
    processes run that revision's code too; the other modules they import are this checkout's."""
    import atexit
    import shutil
    import subprocess
    import tempfile
    import types

    if rev == "working":
        return fast
    package = "src/autorobotist/evaluation/protocols"

    def show(path: str) -> str:
        return subprocess.run(["git", "show", f"{rev}:{package}/{path}"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout

    tag = rev.replace("~", "_").replace("^", "_")
    listed = subprocess.run(["git", "ls-tree", "--full-tree", "--name-only", f"{rev}:{package}"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout.split()
    own = {Path(f).stem: f"_bench_{Path(f).stem}_{tag}" for f in listed if f.startswith("ppo_") and f.endswith(".py")}

    def localise(src: str) -> str:  # the revision's modules import each other (and its helpers run its ppo_envs)
        for stem, name in own.items():
            src = src.replace(f"{PROTOCOLS_PACKAGE}.{stem}", name)
        return src

    tmp = tempfile.mkdtemp(prefix="bench-ppo-")
    atexit.register(shutil.rmtree, tmp, True)
    for stem, name in own.items():
        Path(tmp, f"{name}.py").write_text(localise(show(f"{stem}.py")))
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (tmp, os.environ.get("PYTHONPATH")) if p)
    sys.path.insert(0, tmp)
    name = f"_bench_ppo_{tag}"
    module = types.ModuleType(name)
    module.__file__ = f"{rev}:ppo.py"
    sys.modules[name] = module  # dataclasses look their module up
    exec(compile(localise(show("ppo.py")), module.__file__, "exec"), module.__dict__)
    return module


def cmd_interleaved(args: argparse.Namespace) -> None:
    """Variants ``REV@CORES`` trained side by side, one update each in turn (a baton passed at every
    update's ``learning_rate_at``), in threads of this process; see the module docstring."""
    import threading

    body = sample(args.body) if args.body != "random" else bench_body(args.task, args.size)
    specs = []
    for spec in args.variants:
        rev, _, rest = spec.partition("@")
        cores, _, learner = rest.partition(":")
        if not rev or not cores.isdigit() or int(cores) < 1 or learner not in ("", "split", "whole"):
            raise SystemExit(f"bench_ppo_speed interleaved: variant {spec!r} is not REV@CORES[:split|whole] "
                             f"(e.g. HEAD~1@2, HEAD@2:whole)")
        specs.append((rev, int(cores), _ppo_module(rev), learner))
    n = len(specs)
    turn = threading.Condition()
    state = {"turn": 0}
    finished = [False] * n
    walls = [0.0] * n
    results: list[Any] = [None] * n
    errors: list[BaseException] = []

    def pass_on(k: int) -> None:
        with turn:
            nxt = (k + 1) % n
            while finished[nxt] and nxt != k:
                nxt = (nxt + 1) % n
            state["turn"] = nxt
            turn.notify_all()

    def take(k: int) -> float:
        with turn:
            turn.wait_for(lambda: state["turn"] == k)
        return time.perf_counter()

    def run(k: int) -> None:
        import torch

        # one intra-op thread in this thread too, as an evaluation runs (ppo's protocols set it in their
        # own thread): a thread started here otherwise runs torch's larger ops on several, and at 10×10
        # that gives other bits (another fitness) than the product's single thread
        torch.set_num_threads(1)
        _, cores, module, learner = specs[k]
        cfg = module.PPOConfig() if args.updates is None else module.ShortPPOConfig(
            total_timesteps=512 * args.updates, eval_interval=50)
        started = [take(k)]

        def learning_rate_at(j: int, _real: Any = cfg.learning_rate_at) -> float:
            walls[k] += time.perf_counter() - started[0]
            pass_on(k)
            started[0] = take(k)
            return _real(j)

        object.__setattr__(cfg, "learning_rate_at", learning_rate_at)
        try:
            if args.warm and cores > 1:  # a worker's earlier evaluation: its helpers (kept, where it keeps them)
                module.train(module.ShortPPOConfig(total_timesteps=512, eval_interval=1), body, args.task, args.size,
                             1, module.Clock(), module.Clock(), cores=cores, split_learner=True)
                started[0] = time.perf_counter()
            split = {"split_learner": learner == "split"} if learner else {}
            results[k] = module.train(cfg, body, args.task, args.size, 0, module.Clock(), module.Clock(),
                                      cores=cores, **split)
        except BaseException as exc:  # reported after the other variants have finished
            errors.append(exc)
        finally:
            walls[k] += time.perf_counter() - started[0]
            finished[k] = True
            pass_on(k)

    threads = [threading.Thread(target=run, args=(k,)) for k in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    same = all(r.curve == results[0].curve and r.policy == results[0].policy for r in results)
    updates = results[0].env_steps // 512
    variants = [{"rev": rev, "commit": _commit() if rev == "working" else _rev_commit(rev), "cores": cores,
                 "wall_s": walls[k], "fitness": max(c[1] for c in results[k].curve)}
                | ({"learner": learner} if learner else {})
                for k, (rev, cores, _, learner) in enumerate(specs)]
    append({"kind": "interleaved", "body": args.body, "task": args.task, "size": args.size, "updates": updates,
            "variants": variants, "identical": bool(same), "warm": bool(args.warm)})
    for v in variants:
        log(f"{args.body} {args.task} {args.size}x{args.size} {_variant_label(v)}: {v['wall_s']:.1f} s, "
            f"fitness {v['fitness']!r}")
    log(f"identical: {same}")


def _variant_label(v: dict[str, Any], warm: bool = False) -> str:
    """An interleaved variant as ``REV@CORES[:learner][ (warm)]`` (``warm``: the row ran with ``--warm``)."""
    learner = f":{v['learner']}" if "learner" in v else ""
    return f"{v['rev']}@{v['cores']}{learner}" + (" (warm)" if warm and v["cores"] > 1 else "")


def _rev_commit(rev: str) -> str:
    """The short commit of git revision ``rev``."""
    import subprocess

    return subprocess.run(["git", "rev-parse", "--short", rev], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()


def cmd_values(args: argparse.Namespace) -> None:
    """The rollout's critic values of one update (``n_steps + 1`` steps of 4 envs' rows): one call per step
    (the reference loop's way) against the steps per call that ``rollout_value_steps`` allows here, interleaved, on
    the observation width of each task's seeded random body; the same bits checked."""
    import torch

    from autorobotist.evaluation.protocols.ppo_envs import TrainingEnvs

    n_steps, n_envs, hidden = 128, 4, (64, 64)
    tasks = args.tasks or sorted(TASKS)
    for size in args.sizes:
        for task in tasks:
            envs = TrainingEnvs(task, size, bench_body(task, size), 1.0, n_envs, 1)
            try:
                obs_dim = envs.reset([0] * n_envs).shape[1]
            finally:
                envs.close()
            k = fast.rollout_value_steps(n_steps, n_envs, obs_dim, hidden)
            gen = torch.Generator().manual_seed(BODY_SEED)
            layers, *head = fast.random_critic(obs_dim, hidden, gen)
            obs = torch.randn(n_steps + 1, n_envs, obs_dim, generator=gen)
            times: dict[int, list[float]] = {1: [], k: []}
            with torch.inference_mode():
                same = torch.equal(fast.rollout_values(obs, 1, layers, *head),
                                   fast.rollout_values(obs, k, layers, *head))
                for _ in range(args.repeats):
                    for steps in dict.fromkeys((1, k)):
                        t0 = time.perf_counter()
                        for _ in range(args.calls):
                            fast.rollout_values(obs, steps, layers, *head)
                        times[steps].append(1e3 * (time.perf_counter() - t0) / args.calls)
            row = {"kind": "values", "task": task, "size": size, "obs_dim": obs_dim, "steps_per_call": k,
                   "per_step_ms": times[1], "batched_ms": times[k], "identical": bool(same)}
            append(row)
            log(f"{task} {size}x{size} (obs_dim {obs_dim}): {k} steps per call; one update's values "
                f"{min(times[1]):.2f} ms per step vs {min(times[k]):.2f} ms batched; identical={same}")


SYMBOLS_SO = ROOT.parent / ".cache" / "build" / "simulator-symbols" / "simulator_cpp.so"
"""Where ``native-profile --build-symbols`` puts the simulator built with symbols."""


def build_symbols_so() -> Path:
    """The installed patched simulator's source (scripts/setup.sh's ``.cache/build/evogym-2.0.0-patched``)
    built again with ``-O3 -g`` and not stripped (pybind11 strips Release builds; RelWithDebInfo with
    Release's ``-O3`` keeps the code and the symbols): :data:`SYMBOLS_SO`.  Profiling only."""
    import shutil
    import subprocess
    import tempfile
    import zipfile

    src = ROOT.parent / ".cache" / "build" / "evogym-2.0.0-patched"
    if not (src / "setup.py").is_file():
        raise SystemExit(f"{src} is missing: run scripts/setup.sh first (it builds the patched simulator there)")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "src"
        shutil.copytree(src, work, ignore=shutil.ignore_patterns("build", "dist", "*.egg-info"))
        setup = work / "setup.py"
        text = setup.read_text()
        for old, new in (("        cfg = 'Release'\n", "        cfg = 'RelWithDebInfo'\n"),
                         ("cmake_args += ['-DCMAKE_BUILD_TYPE=' + cfg]",
                          "cmake_args += ['-DCMAKE_BUILD_TYPE=' + cfg, "
                          "'-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O3 -g -DNDEBUG']")):
            if old not in text:
                raise SystemExit(f"{setup}: cannot find {old.strip()!r}; evogym's setup.py changed")
            text = text.replace(old, new)
        setup.write_text(text)
        log("building the patched simulator with symbols (about a minute)")
        subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                        str(Path(tmp) / "dist"), "."], cwd=work, check=True)
        wheel = next((Path(tmp) / "dist").glob("evogym-*.whl"))
        with zipfile.ZipFile(wheel) as z:
            name = next(n for n in z.namelist() if n.startswith("evogym/simulator_cpp") and n.endswith(".so"))
            SYMBOLS_SO.parent.mkdir(parents=True, exist_ok=True)
            SYMBOLS_SO.write_bytes(z.read(name))
    return SYMBOLS_SO


_LOAD_SO = ("import importlib.machinery as M, importlib.util as U; "
            "l = M.ExtensionFileLoader('evogym.simulator_cpp', so); "
            "s = U.spec_from_file_location('evogym.simulator_cpp', so, loader=l); "
            "m = U.module_from_spec(s); sys.modules['evogym.simulator_cpp'] = m; s.loader.exec_module(m)")
"""Python statements (one line) loading the simulator build at path ``so`` as ``evogym.simulator_cpp``, before
evogym is imported: how a benchmark child process runs another build than the installed one."""

_REPLAY = f"""
import sys, warnings
warnings.filterwarnings("ignore")
so, ops_path, bench_dir = sys.argv[1], sys.argv[2], sys.argv[3]
if so != "-": {_LOAD_SO}
import pickle
sys.path.insert(0, bench_dir)
import evogym.simulator_cpp as cpp
from bench_ppo_speed import floor_seconds
task, size, body, env_ops = pickle.loads(open(ops_path, "rb").read())
total, steps = floor_seconds(task, size, body, env_ops)
print(cpp.AUTOROBOTIST_SIMULATOR_BUILD, total, steps)
"""


def cmd_halves(args: argparse.Namespace) -> None:
    """FusedEnv's C++ half vs its numpy pieces vs the bare simulator, interleaved, per task and size."""
    from autorobotist.tasks.envs import make_env
    from autorobotist.tasks.fused import STEP_VAR, FusedEnv

    chunk = args.chunk
    for size in args.sizes:
        for task in args.tasks or list(TASKS):
            body = bench_body(task, size)
            envs: dict[str, FusedEnv] = {}
            previous = os.environ.get(STEP_VAR)
            try:
                for half in ("native", "python", "floor"):
                    os.environ[STEP_VAR] = "python" if half == "floor" else half
                    envs[half] = FusedEnv(make_env(task, size, body), task, 1.0)
            finally:
                if previous is None:
                    os.environ.pop(STEP_VAR, None)
                else:
                    os.environ[STEP_VAR] = previous
            native = envs["native"].native
            floor_env = envs["floor"]
            set_action, sim = floor_env._set_action, floor_env.sim  # EvoSim's C++ set_action, bound once
            rng = np.random.default_rng([BODY_SEED, size])
            n_act = floor_env.low.shape[0]
            limit = floor_env.max_steps or 10 ** 9
            times: dict[str, list[float]] = {h: [] for h in envs}
            identical = True
            for env in envs.values():
                env.reset(seed=0)
            steps_done = 0
            t_end = time.perf_counter() + args.seconds
            while time.perf_counter() < t_end:
                acts = rng.normal(0.0, 0.6, (chunk, n_act))
                if steps_done + chunk >= limit:  # a fresh episode, outside the timed chunks
                    for env in envs.values():
                        env.reset(seed=0)
                    steps_done = 0
                clipped = np.clip(acts + 1.0, floor_env.low, floor_env.high)
                out: dict[str, list] = {}
                for half, env in envs.items():
                    if half == "floor":
                        t0 = time.perf_counter()
                        for a in clipped:
                            set_action("robot", a)
                            sim.step()
                        times[half].append(time.perf_counter() - t0)
                        continue
                    step = env.step
                    t0 = time.perf_counter()
                    res = [step(a) for a in acts]
                    times[half].append(time.perf_counter() - t0)
                    out[half] = res
                for (o1, r1, te1, tr1), (o2, r2, te2, tr2) in zip(out["native"], out["python"], strict=True):
                    identical &= (o1.tobytes() == o2.tobytes() and np.float64(r1).tobytes() == np.float64(r2).tobytes()
                                  and (te1, tr1) == (te2, tr2))
                steps_done += chunk
                if any(te or tr for _, _, te, tr in out["python"]):
                    for env in envs.values():
                        env.reset(seed=0)
                    steps_done = 0
            for env in envs.values():
                env.close()
            us = {h: 1e6 * statistics.median(v) / chunk for h, v in times.items()}
            row = {"kind": "halves", "task": task, "size": size, "body": body.hash, "chunk": chunk,
                   "chunks": len(times["native"]), "native": bool(native), "identical": bool(identical),
                   "native_us": us["native"], "python_us": us["python"], "floor_us": us["floor"],
                   "commit": _commit()}
            append(row)
            log(f"{task} {size}x{size}: C++ half {us['native']:.0f} µs/step (native={native}), numpy pieces "
                f"{us['python']:.0f}, bare simulator {us['floor']:.0f}; identical={identical}")


def cmd_floor_builds(args: argparse.Namespace) -> None:
    """The training floor (``EvoSim.set_action`` + ``step`` on bare simulators replaying a short PPO run's
    own actions) of two simulator builds side by side: ``--old`` (a patched wheel or its
    ``simulator_cpp*.so``) against the installed build (or ``--new``), each in its own process, interleaved (old, new,
    old, new), one seeded random body per task and size; how the cost model's ``TRAIN_SIM_S_PER_STEP``
    moves with a physics change."""
    import pickle
    import subprocess
    import tempfile
    import zipfile

    with tempfile.TemporaryDirectory() as tmp:
        def extension(build: str, label: str) -> str:
            """The simulator_cpp*.so of a wheel or a .so path (``-``: the installed build)."""
            path = Path(build)
            if build == "-" or path.suffix != ".whl":
                return build
            with zipfile.ZipFile(path) as z:
                name = next(n for n in z.namelist() if n.startswith("evogym/simulator_cpp") and n.endswith(".so"))
                (Path(tmp) / label).mkdir()
                so = Path(tmp) / label / Path(name).name
                so.write_bytes(z.read(name))
            return str(so)

        so, new_so = extension(args.old, "old"), extension(args.new, "new")
        cfg = ShortPPOConfig(total_timesteps=512 * args.updates, eval_interval=10 ** 6)
        env = {**os.environ, "PYTHONPATH": str(ROOT.parent / "src")}
        for size in args.sizes:
            for task in args.tasks or list(TASKS):
                body = bench_body(task, size)
                _, _, ops = _recording_train(cfg, body, task, size, 0)
                ops_path = Path(tmp) / "ops.pkl"
                ops_path.write_bytes(pickle.dumps((task, size, body, ops)))
                got: dict[str, list[float]] = {"old": [], "new": []}
                builds: dict[str, str] = {}
                for r in range(args.repeats):  # interleaved, the order alternating: old new, new old, ...
                    for variant, path in (("old", so), ("new", new_so))[::1 if r % 2 == 0 else -1]:
                        out = subprocess.run([sys.executable, "-c", _REPLAY, path, str(ops_path), str(ROOT)],
                                             check=True, capture_output=True, text=True, env=env).stdout.split()
                        builds[variant] = out[-3]
                        got[variant].append(1e6 * float(out[-2]) / int(out[-1]))
                paired = [n / o for n, o in zip(got["new"], got["old"], strict=True)]
                row = {"kind": "floor_builds", "task": task, "size": size, "body": body.hash,
                       "updates": cfg.n_updates, "old_build": builds["old"], "new_build": builds["new"],
                       "old_us": min(got["old"]), "new_us": min(got["new"]),
                       "old_all_us": got["old"], "new_all_us": got["new"],
                       "ratio_paired_median": statistics.median(paired)}
                row["ratio"] = row["new_us"] / row["old_us"]
                append(row)
                log(f"{task} {size}x{size} floor: {builds['old']} {row['old_us']:.0f} µs/step, {builds['new']} "
                    f"{row['new_us']:.0f}; new/old {row['ratio']:.3f} (best of {args.repeats}), median of the "
                    f"{args.repeats} interleaved pairs {row['ratio_paired_median']:.3f}")


def _symbol(cell: str) -> str:
    """A symbol from ``perf report``'s symbol column, without the padding and the empty columns after it."""
    return cell.split("  ")[0].strip()


def cmd_native_profile(args: argparse.Namespace) -> None:
    """Shares of a training run's CPU samples by shared library (``perf record``, after a warm-up
    delay so imports are excluded): the simulator, the Python interpreter, torch, numpy, libc; with
    ``--symbols`` (a simulator built with symbols, :func:`build_symbols_so`, loaded in place of the
    installed one: the same source and optimisation) also the simulator's functions."""
    import shutil
    import subprocess
    import tempfile

    perf = shutil.which("perf")
    if perf is None:
        raise SystemExit("native-profile needs Linux perf (apt install linux-perf)")
    so: Path | None = None
    if args.build_symbols:
        so = build_symbols_so()
    elif args.symbols:
        so = SYMBOLS_SO
        if not so.is_file():
            raise SystemExit(f"{so} is missing: run native-profile --build-symbols once")
    load = ""
    if so is not None:  # the symbols build as evogym.simulator_cpp, before evogym is imported
        load = f"so = {str(so)!r}; {_LOAD_SO}; "
    code = ("import sys, warnings; warnings.filterwarnings('ignore'); "
            f"sys.path[:0] = [{str(Path(__file__).parent)!r}, {str(Path(__file__).parents[1] / 'src')!r}]; "
            + load +
            "from bench_ppo_speed import bench_body; from autorobotist.evaluation.protocols import ppo; "
            "from autorobotist.evaluation.protocols.ppo import ShortPPOConfig, Clock; "
            "import torch; torch.set_num_threads(1); "
            f"b = bench_body({{task!r}}, {{size}}); "
            f"ppo.train(ShortPPOConfig(total_timesteps=512 * {args.updates}, eval_interval=10 ** 6), b, "
            "{task!r}, {size}, 0, Clock(), Clock()); "
            "import evogym.simulator_cpp as cpp; print('BUILD', cpp.AUTOROBOTIST_SIMULATOR_BUILD)")
    for task in args.tasks or ["Walker-v0"]:
        for size in args.sizes:
            with tempfile.TemporaryDirectory() as tmp:
                data = Path(tmp) / "perf.data"
                run = subprocess.run([perf, "record", "-q", "-D", str(int(1000 * args.delay)), "-F", "499", "-o",
                                      str(data), "--", sys.executable, "-c", code.format(task=task, size=size)],
                                     check=True, capture_output=True, text=True,
                                     env={**os.environ, "OMP_NUM_THREADS": "1"})
                build = next((line.split()[1] for line in run.stdout.splitlines() if line.startswith("BUILD ")), "?")
                out = subprocess.run([perf, "report", "-i", str(data), "--no-children", "--sort", "dso", "--stdio"],
                                     check=True, capture_output=True, text=True).stdout
                functions: dict[str, float] = {}
                if so is not None:
                    by_symbol = subprocess.run(
                        [perf, "report", "-i", str(data), "--no-children", "--sort", "dso,symbol", "--stdio"],
                        check=True, capture_output=True, text=True).stdout
                    for line in by_symbol.splitlines():
                        parts = line.split(None, 3)
                        if (len(parts) == 4 and parts[0].endswith("%") and parts[1].startswith("simulator_cpp")
                                and parts[2] == "[.]"):
                            functions[_symbol(parts[3])] = float(parts[0].rstrip("%")) / 100
            shares: dict[str, float] = {}
            for line in out.splitlines():
                parts = line.split()
                if len(parts) == 2 and parts[0].endswith("%"):
                    name = parts[1]
                    group = ("simulator (C++)" if name.startswith("simulator_cpp") else
                             "Python interpreter" if name.startswith("libpython") else
                             "torch" if name.startswith(("libtorch", "libc10")) else
                             "numpy" if name.startswith("_multiarray") else
                             "libc / libm" if name.startswith(("libc.so", "libm.so")) else "other")
                    shares[group] = shares.get(group, 0.0) + float(parts[0].rstrip("%")) / 100
            row: dict[str, Any] = {"kind": "native_profile", "task": task, "size": size, "updates": args.updates + 1,
                                   "delay_s": args.delay, "simulator": build, "shares": shares}
            if functions:
                top = sorted(functions.items(), key=lambda kv: -kv[1])[:8]
                row["simulator_functions"] = {k: round(v, 4) for k, v in top}
            append(row)
            log(f"{task} {size}x{size} native profile: " + ", ".join(f"{k} {100 * v:.1f} %" for k, v in
                                                                     sorted(shares.items(), key=lambda kv: -kv[1])))
            if functions:
                log("  simulator functions: " + ", ".join(f"{k} {100 * v:.1f} %" for k, v in top))


def cmd_profile(args: argparse.Namespace) -> None:
    import cProfile
    import io
    import pstats

    cfg = ShortPPOConfig(total_timesteps=512 * args.updates, eval_interval=10 ** 6)
    for task in args.tasks or ["Walker-v0"]:
        body = bench_body(task, 10)
        prof = cProfile.Profile()
        prof.enable()
        fast.train(cfg, body, task, 10, 0, Clock(), Clock())
        prof.disable()
        buf = io.StringIO()
        stats = pstats.Stats(prof, stream=buf)
        total = sum(v[2] for v in stats.stats.values())  # type: ignore[attr-defined]
        top = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:12]  # type: ignore[attr-defined]
        rows = [{"function": f"{Path(k[0]).name}:{k[2]}", "tottime_share": v[2] / total} for k, v in top]
        append({"kind": "profile", "task": task, "size": 10, "updates": cfg.n_updates, "top": rows})
        for r in rows:
            log(f"{task} 10x10 {r['function']}: {100 * r['tottime_share']:.1f} %")


def _rows(kind: str) -> list[dict[str, Any]]:
    """The data file's rows of one kind of measurement (``what``), flat (:func:`_results.flat_row`)."""
    return [flat_row(r) for r in read_jsonl(DATA) if r.get("what") == kind]


def report() -> str:
    """The body of this benchmark's RESULTS.md section, from the data file."""
    lines = ["Process CPU time per training env step of the `paper` recipe (`ppo-short` prefix runs of the same",
             "loop), one seeded random body per task and size, on this project's 2-core machine; reference",
             "(`ppo_reference.train_reference`, the reference loop) and new (`ppo.train`) interleaved in",
             "one run, the best of the repeats; the floor is the same actions through bare simulators",
             "(`set_action` + `step`).  `identical`: same evaluation curve and policy bytes.  Load: the",
             "1-minute load average when the line was written (2 cores).", ""]
    steps = {}
    for r in _rows("steps"):
        steps[(r["task"], r["size"])] = r  # the latest measurement of each
    if steps:
        whens = sorted((r.get("time") or "")[:16].replace("T", " ") for r in steps.values())
        lines += [f"The latest measurement of each task and size ({whens[0]} to {whens[-1]} UTC):", "",
                  "| task | size | updates | today µs/step | new µs/step | floor µs/step | speed-up | today/floor | "
                  "new/floor | new env side µs | new learner µs | EvoGym's Python step µs | identical | load |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
        for (task, size), r in sorted(steps.items(), key=lambda kv: (kv[0][1], kv[0][0])):
            extra = (f"{r['env_side_us']:.0f} | {r['learner_us']:.0f} | {r['ref_env_us'] - r['floor_us']:.0f}"
                     if "ref_env_us" in r else "— | — | —")
            lines.append(f"| {task} | {size}×{size} | {r['updates']} | {r['ref_us']:.0f} | {r['new_us']:.0f} | "
                         f"{r['floor_us']:.0f} | {r['speedup']:.2f}× | {r['ref_ratio']:.2f} | {r['new_ratio']:.2f} | "
                         f"{extra} | {'yes' if r['identical'] else '**no**'} | {r['load']:.1f} |")
        lines += ["", "Read with care: these short runs (the updates column) carry env creation and one final "
                  "evaluation episode in both loops, so both ratios to the floor are overstated against a "
                  "1001-update run; a negative env side is a floor replay that came out slower than the "
                  "loop's own steps, i.e. noise of this shared VM (the env step's C++ half costs what the bare "
                  "simulator does, so the difference is small and the noise shows). The speed-up column is the "
                  "firmer number; the marginal rows below are the per-step costs.", ""]
    halves = {}
    for r in _rows("halves"):
        halves[(r["task"], r["size"])] = r  # the latest measurement of each
    if halves:
        whens = sorted(r["time"][:16].replace("T", " ") for r in halves.values())
        lines += [f"The env step alone (`bench_ppo_speed.py halves`, {whens[0]} to {whens[-1]} UTC): "
                  "`FusedEnv` with its C++ half, with its numpy pieces (`AUTOROBOTIST_FUSED_STEP=python`) and the "
                  "bare simulator (`set_action` + `step`) on the same random actions, interleaved in chunks of "
                  "steps, the median chunk's wall µs per step; `identical`: both halves gave the same "
                  "observations, rewards and ends bit for bit:", "",
                  "| task | size | C++ half µs | numpy pieces µs | bare simulator µs | C++ half / bare | "
                  "numpy / bare | C++ half used | identical | chunks | commit | load |",
                  "|---|---|---:|---:|---:|---:|---:|---|---|---:|---|---:|"]
        for (task, size), r in sorted(halves.items(), key=lambda kv: (kv[0][1], kv[0][0])):
            lines.append(f"| {task} | {size}×{size} | {r['native_us']:.0f} | {r['python_us']:.0f} | "
                         f"{r['floor_us']:.0f} | {r['native_us'] / r['floor_us']:.2f} | "
                         f"{r['python_us'] / r['floor_us']:.2f} | {'yes' if r['native'] else 'no'} | "
                         f"{'yes' if r['identical'] else '**no**'} | {r['chunks']} | {r['commit']} | "
                         f"{r['load']:.1f} |")
        lines.append("")
    marginal = _rows("marginal")
    if marginal:
        lines += ["Per-step costs as the difference of two budgets (the updates given; env creation and the final "
                  "evaluation episode cancel), reference and new interleaved in one run; every measurement is "
                  "listed (the difference of two runs doubles this VM's run-to-run noise):", "",
                  "| when (UTC) | task | size | updates | today µs/step | new µs/step | floor µs/step | speed-up | "
                  "today/floor | new/floor | new env side µs | new learner µs | load |",
                  "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in sorted(marginal, key=lambda r: (r["size"], r["task"], r["time"])):
            lines.append(f"| {r['time'][:16].replace('T', ' ')} | {r['task']} | {r['size']}×{r['size']} | "
                         f"{r['updates'][0]}→{r['updates'][1]} | {r['ref_us']:.0f} | {r['new_us']:.0f} | "
                         f"{r['floor_us']:.0f} | {r['speedup']:.2f}× | {r['ref_ratio']:.2f} | {r['new_ratio']:.2f} | "
                         f"{r['env_side_us']:.0f} | {r['learner_us']:.0f} | {r['load']:.1f} |")
        lines += ["", "A row whose new loop comes out slower than the reference (speed-up < 1) or whose env side is "
                  "negative contradicts the steps table above and the bit-identical work both loops do: it is this "
                  "VM's noise (identical 10-second runs differ by up to 20 % even at load ≈ 1), not the loop. The "
                  "runs at 6→36 updates (the longest) give 1.75–1.76 on Walker, Carrier and Pusher at 5×5.", ""]
    per_update = _rows("learner")
    if per_update:
        lines += ["Per-step costs as medians over one run's updates (`bench_ppo_speed.py learner`: between two "
                  "updates' starts, the process CPU less the env-step clock is the learner's, 512 env steps' "
                  "worth; the env steps less the bare simulator on the same actions, replayed in chunks of 128 "
                  "steps per env, is the env side; the run's seeded random body, one torch thread, updates 3–40 "
                  "of 41, no evaluation episode among them). Robust to this VM's slow spells where the difference "
                  "of two runs (`marginal`, above) is not; the cost model's learner and env side come from these "
                  "rows. On 2 cores the CPU leaves out the helper's, and the walls are the learner's process's "
                  "(split: the critic half of each update in the helper, as in runs of 256 updates or more):", "",
                  "| when (UTC) | CPU | task | size | cores | learner µs/step (quartiles) | env steps µs | "
                  "floor µs | env side µs | total µs | total/floor | wall: learner µs | wall: env steps µs | "
                  "wall µs | same run | load |",
                  "|---|---|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
        for r in sorted(per_update, key=lambda r: (r["size"], r.get("cores", 1), r["task"], r["time"])):
            one = r.get("cores", 1) == 1

            def cell(key: str, spec: str, r: dict[str, Any] = r, show: bool = True) -> str:
                return format(r[key], spec) if show and r.get(key) is not None else "–"

            lines.append(f"| {r['time'][:16].replace('T', ' ')} | {r['cpu']} | {r['task']} | {r['size']}×{r['size']} | "
                         f"{r.get('cores', 1)}{' (split)' if r.get('split_learner') else ''} | "
                         f"{r['learner_us']:.1f} ({r['learner_q1_us']:.1f}–{r['learner_q3_us']:.1f}) | "
                         f"{r['env_us']:.0f} | {r['floor_us']:.0f} | {cell('env_side_us', '.0f', show=one)} | "
                         f"{r['total_us']:.0f} | {cell('new_ratio', '.2f', show=one)} | "
                         f"{cell('learner_wall_us', '.1f')} | {cell('env_wall_us', '.0f')} | "
                         f"{cell('wall_us', '.0f')} | {'yes' if r['same_run'] else 'NO'} | {r['load']:.1f} |")
        cal = learner_calibration(per_update)
        lines += ["", "What the cost model takes from these rows (`learner_calibration`; `experiment/cost.py` "
                  "`LEARNER_S_PER_STEP`, `ENV_SIDE_S_PER_STEP`, `LOCKSTEP_SHARE`, `MULTI_LEARNER_S_PER_STEP`): "
                  "per task the median of its 1-core rows' learner, µs per training step (runs in brackets):", "",
                  "| size | " + " | ".join(sorted({t for t, _ in cal["learner_us"]})) + " | median |",
                  "|---|" + "---:|" * (len({t for t, _ in cal["learner_us"]}) + 1)]
        for size in sorted(cal["learner_other_us"]):
            cells = [f"{v:.1f} ({cal['passes'][(t, s)]})" for (t, s), v in sorted(cal["learner_us"].items())
                     if s == size]
            lines.append(f"| {size}×{size} | " + " | ".join(cells) + f" | {cal['learner_other_us'][size]:.1f} |")
        lines += ["", "- Env side (every 1-core row's, median): "
                  + "; ".join(f"{s}×{s} {v:.1f} µs" for s, v in sorted(cal["env_side_us"].items())) + "."]
        for size, (med, lo, hi, n) in sorted(cal.get("lockstep", {}).items()):
            lines.append(f"- 2 cores, {size}×{size}: lock-step share {med:.3f} ({lo:.3f} to {hi:.3f}, {n} rows).")
        for (kind, size), v in sorted(cal.get("several", {}).items(), key=lambda kv: (kv[0][1], kv[0][0])):
            ratios = ", ".join(f"{t} {x:.2f}" for t, x in v["wall_ratio"])
            lines.append(f"- 2 cores, {size}×{size}, learner {kind}: learner wall {v['learner_delta_us']:+.1f} µs/step "
                         f"({v['learner_delta_range'][0]:+.1f} to {v['learner_delta_range'][1]:+.1f}); a training "
                         f"update's wall over its 1-core time: {ratios}.")
        lines.append("")
    values = {}
    for r in _rows("values"):
        values[(r["task"], r["size"])] = r  # the latest measurement of each
    if values:
        lines += ["The rollout's critic values of one update (129 steps × 4 envs' rows; `bench_ppo_speed.py values`): "
                  "one call per step, as the loop did before, against the steps per call that "
                  "`ppo.rollout_value_steps` allows on the machine, interleaved, best of the repeats, on the "
                  "observation width of each task's seeded random body; `identical`: the same bits:", "",
                  "| task | size | obs_dim | CPU | steps per call | per step ms | batched ms | ratio | identical | "
                  "load |", "|---|---|---:|---|---:|---:|---:|---:|---|---:|"]
        for (task, size), r in sorted(values.items(), key=lambda kv: (kv[0][1], kv[0][0])):
            lines.append(f"| {task} | {size}×{size} | {r['obs_dim']} | {r.get('cpu') or '—'} | {r['steps_per_call']} | "
                         f"{min(r['per_step_ms']):.2f} | {min(r['batched_ms']):.2f} | "
                         f"{min(r['batched_ms']) / min(r['per_step_ms']):.2f} | "
                         f"{'yes' if r['identical'] else '**no**'} | {r['load']:.1f} |")
        lines.append("")
    full = _rows("full")
    if full:
        lines += ["Whole `paper` evaluations (1001 updates, 512,512 steps, Walker-v0 5×5, seed 0; rows without a "
                  "CPU are the reference Intel Xeon's; the same code gives another fitness on another kind of "
                  "CPU, docs/protocols.md):", "",
                  "| when (UTC) | body | variant | code | CPU | fitness | CPU min | wall min | load |",
                  "|---|---|---|---|---|---:|---:|---:|---:|"]
        for r in full:
            load = "5–9†" if r["load"] is None else f"{r['load']:.1f}"
            when = (r.get("time") or "")[:16].replace("T", " ") or "?"
            lines.append(f"| {when} | {r['body']} | {r['variant']} | {r.get('code', '?')} | "
                         f"{r.get('cpu') or 'Intel Xeon'} | {r['fitness']!r} | "
                         f"{r['cpu_min']:.2f} | {r['wall_min']:.2f} | {load} |")
        lines.append("")
        if any(r["load"] is None for r in full):
            lines += ["† reconstructed from the benchmark's log lines (the data lines of this session's first runs "
                      "were lost before they were committed): fitness, CPU and wall as logged; the 1-minute load "
                      "was 5–9 during these runs (other sessions' tests on the 2 cores).", ""]
    inter = _rows("interleaved")
    if inter:
        lines += ["Whole trainings side by side (`bench_ppo_speed.py interleaved`: the variants in one process, one "
                  "update each in turn, so a slow spell of the machine falls on all of them; wall seconds of each "
                  "variant's own turns; `REV@c`: that commit's `ppo.py` on c cores per evaluation; the ratios "
                  "divide by the first variant on 1 core of the same commit):", "",
                  "| when (UTC) | body | task | size | updates | CPU | variant | commit | wall s | ratio | fitness | "
                  "identical | load |",
                  "|---|---|---|---|---:|---|---|---|---:|---:|---:|---|---:|"]
        for r in inter:
            ones = {v["commit"]: v["wall_s"] for v in reversed(r["variants"]) if v["cores"] == 1}
            for v in r["variants"]:
                base = ones.get(v["commit"])
                ratio = f"{v['wall_s'] / base:.2f}" if base else "—"
                lines.append(f"| {r['time'][:16].replace('T', ' ')} | {r['body']} | {r['task']} | "
                             f"{r['size']}×{r['size']} | {r['updates']} | {r['cpu']} | "
                             f"{_variant_label(v, r.get('warm', False))} | "
                             f"{v['commit']} | {v['wall_s']:.1f} | {ratio} | {v['fitness']!r} | "
                             f"{'yes' if r['identical'] else '**no**'} | {r['load']:.1f} |")
        lines += ["", "A `+` after a commit: the tree had uncommitted changes (in the rows of Dec 18 06:50–07:17, "
                  "here and in the table above, only docs, tests or this data file; since then only code counts). "
                  "Interleaving is steadier against the machine's drifts but not free: "
                  "at every turn a variant finds its caches cold, and a multi-core variant's helpers have been "
                  "blocked through the other turns, so these c-core ratios are likely higher than those of runs "
                  "one after the other (the 5×5 biped gave 0.66–0.69 that way on Dec 18, table above). During the "
                  "biped run of 06:50 a 30-second socket test also ran on the machine. Until Dec 18 10:00 a commit's "
                  "variant took only its `ppo.py` from the commit (its env transport, `ppo_envs.py`, was the "
                  "checkout's); since then it takes both. `(warm)`: `--warm`, the variant first ran a 2-update "
                  "training untimed, so its helpers are those its process kept (a worker's later evaluations). "
                  "`:split` / `:whole`: the variant's learner fixed. Until Dec 18 13:40 a variant's thread ran "
                  "torch with its default intra-op threads (the process's setting does not reach a new thread): "
                  "at 10×10 that gave another fitness than the product's single thread (0.7395… for 1.0246… at "
                  "151 updates of the random Walker body, 13:25 row, which caught it) and let a '1-core' variant "
                  "use the second core for its larger ops; the 5×5 rows are unaffected (their ops are too small "
                  "to be split; the biped's fitness is the product's). Since then each variant's thread sets one "
                  "thread.", ""]
    cores = _rows("cores")
    old = [r for r in cores if "transport" not in r]
    cores = [r for r in cores if "transport" in r]
    if cores:
        lines += ["Cores per evaluation (`ppo.train` with its training envs on 1 and on c cores, interleaved, "
                  "best of the repeats, wall seconds; `helpers`: `kept from a warm-up run` where the timed runs "
                  "find their helper processes kept from an untimed run, as a pool worker's evaluations after its "
                  "first do, so their start-up (about 1.6 s with the critic host's torch import) is not in the "
                  "wall; `not recorded` before Dec 18 18:40, where the first 2-core repeat started its helpers; "
                  "`learner s`: the "
                  "best wall outside env steps and evaluation episodes, start-up included, 1 core / c cores, where "
                  "recorded; `identical`: the same curve and policy bytes on every core count and learner):", "",
                  "| body | task | size | updates | evaluation episodes | cores | learner | helpers | CPU | "
                  "1-core wall s | c-core wall s | c-core / 1-core | each repeat | learner s | identical | load |",
                  "|---|---|---|---:|---|---:|---|---|---|---:|---:|---:|---|---:|---|---:|"]
        latest = {(r["body"], r["task"], r["size"], r["updates"], r["cores"], r["transport"], r.get("learner"),
                   r.get("cpu"), r.get("eval_interval", 10 ** 6), r.get("helpers"), r.get("code")): r for r in cores}
        for r in latest.values():
            learner = r.get("learner") or ("critic half in the helper" if "critic half" in r["transport"]
                                           else "all in the first process")
            every = r.get("eval_interval", 10 ** 6)
            evals = f"every {every} updates" if every < r["updates"] else "the last only"
            each = ", ".join(f"{c / one:.2f}" for one, c in zip(r["wall_1"], r["wall_c"], strict=True))
            lines.append(f"| {r['body']} | {r['task']} | {r['size']}×{r['size']} | {r['updates']} | {evals} | "
                         f"{r['cores']} | {learner} | {r.get('helpers', 'not recorded')} | "
                         f"{r.get('cpu') or 'Intel Xeon'} | "
                         f"{min(r['wall_1']):.1f} | {min(r['wall_c']):.1f} | {r['ratio_min']:.2f} | {each} | "
                         + (f"{min(r['learner_1']):.2f} / {min(r['learner_c']):.2f}" if "learner_1" in r else "—")
                         + f" | {'yes' if r['identical'] else '**no**'} | {r['load']:.1f} |")
        lines += ["", "A whole `paper`-budget evaluation of the biped (1001 updates, an evaluation episode every 50: "
                  "`cores --eval-interval 50 --learners split`) gave 0.63 and 0.64 in its two repeats on Dec 18 "
                  "16:26–16:38 (helpers started in the first 2-core run), where the same evaluation interleaved "
                  "update by update (`interleaved`, above) gave 0.70–0.71: that interleaving costs the 2-core "
                  "variant more. After the 2-core path's trims of Dec 18 evening (step rows as views, the kept "
                  "step arrays, GAE's elementwise terms at once, both learner halves computing the clip "
                  "coefficient, a helper kept across torch's own environment variable), with kept helpers: 0.59 "
                  "and 0.61 at commit eb7a661 (18:26–18:38; a slow spell at its start), and 0.60 and "
                  "0.59 at f7d90fb, which also reads the channel without a poll call per step (18:44–18:55, a "
                  "quiet machine), and 0.58 and 0.58 at 9faa9ac (the "
                  "same code; 19:10–19:22); the task's seeded random 5×5 "
                  "Walker body, the same way, 0.57 and 0.60 (93555bd, 19:39–19:48). "
                  "On the AMD EPYC VM the same 2-core measurement varies from run to run far more than on the "
                  "Xeon (5×5 biped: 0.77–0.83 at 61 updates, 0.90 at 251). The split learner's gain is in the "
                  "`learner s` column: its per-update saving (about 6 ms at 5×5) against the helper's torch import "
                  "(about 1.5 s), which is why runs of fewer than 256 updates keep the learner whole "
                  "(`SPLIT_LEARNER_MIN_UPDATES`)."]
        lines.append("")
    if old:
        lines += ["Before the step transport was changed (pickled arrays, blocking reads), 2 cores were slower "
                  "than 1 on this VM:", ""]
        for r in old:
            lines.append(f"- {r['task']} {r['size']}×{r['size']}, {r['updates']} updates: best 2-core / best "
                         f"1-core {r['ratio_min']:.2f}; identical={r['identical']}; load {r['load']:.1f}")
        lines.append("")
    builds = _rows("floor_builds")
    if builds:
        lines += ["Training floors of two simulator builds side by side (`bench_ppo_speed.py floor-builds`: "
                  "`EvoSim.set_action` + `step` on bare simulators replaying the same short PPO run's actions, "
                  "each build in its own process, interleaved, best of the repeats; µs per step; rows since "
                  "Dec 17 21:30 also give the median of the interleaved pairs' ratios, the steadier figure on a "
                  "noisy machine):", "",
                  "| when (UTC) | task | size | old build | µs/step | new build | µs/step | new / old | "
                  "median pair | pairs | load |",
                  "|---|---|---|---|---:|---|---:|---:|---:|---:|---:|"]
        for r in builds:
            med = f"{r['ratio_paired_median']:.3f}" if "ratio_paired_median" in r else "—"
            pairs = len(r["old_all_us"]) if "old_all_us" in r else "—"
            lines.append(f"| {r['time'][:16].replace('T', ' ')} | {r['task']} | {r['size']}×{r['size']} | "
                         f"{r['old_build']} | {r['old_us']:.0f} | {r['new_build']} | {r['new_us']:.0f} | "
                         f"{r['ratio']:.3f} | {med} | {pairs} | {r['load']:.1f} |")
        lines.append("")
    native = _rows("native_profile")
    if native:
        lines += ["Where a new training step's CPU goes by library (`perf record` of a fast-loop run after its "
                  "imports; `bench_ppo_speed.py native-profile`; the installed simulator has no symbols: its "
                  "functions are split below where a row was run with `--symbols`):", "",
                  "| task | size | updates | simulator (C++) | Python interpreter | torch | numpy | libc / libm | "
                  "other | load |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in native:
            sh = r["shares"]
            cells = " | ".join(f"{100 * sh.get(k, 0.0):.1f} %" for k in
                               ("simulator (C++)", "Python interpreter", "torch", "numpy", "libc / libm", "other"))
            lines.append(f"| {r['task']} | {r['size']}×{r['size']} | {r['updates']} | {cells} | {r['load']:.1f} |")
        lines.append("")
        funcs = [r for r in native if r.get("simulator_functions")]
        if funcs:
            lines += ["The simulator's own functions in those runs (`native-profile --symbols`: the same patched "
                      "source built with `-O3 -g` and not stripped, loaded in place of the installed build; share of "
                      "all the run's samples, top 8; `fs_*` are the fast-static substep's, "
                      "`count_object_self_collisions` is stock's end-of-substep self-collision check):", ""]
            for r in funcs:
                ranked = sorted(r["simulator_functions"].items(), key=lambda kv: -kv[1])
                top = ", ".join(f"`{_symbol(k)}` {100 * v:.1f} %" for k, v in ranked)
                lines.append(f"- {r['task']} {r['size']}×{r['size']}, simulator "
                             f"{r.get('simulator', 'fast-static-61716f0648b9')} ({r['updates']} updates, load "
                             f"{r['load']:.1f}): {top}")
            lines.append("")
    prof = _rows("profile")
    if prof:
        lines += ["Where a new 10×10 training step's time goes (cProfile, own time per function, top 12):", ""]
        for r in prof:
            top = ", ".join(f"`{t['function']}` {100 * t['tottime_share']:.0f} %" for t in r["top"])
            lines.append(f"- {r['task']} ({r['updates']} updates): {top}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def cmd_report(_: argparse.Namespace) -> None:
    from _results import write_section

    write_section(RESULTS_MD, SECTION, report())
    log(f"wrote {SECTION} in {RESULTS_MD}")


def main(argv: list[str] | None = None) -> int:
    import torch

    torch.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("steps")
    p.add_argument("--tasks", nargs="*")
    p.add_argument("--sizes", nargs="*", type=int, default=[5, 10])
    p.add_argument("--updates", type=int, default=9, help="the run does updates + 1")
    p.add_argument("--repeats", type=int, default=2)
    p = sub.add_parser("marginal")
    p.add_argument("--tasks", nargs="*")
    p.add_argument("--sizes", nargs="*", type=int, default=[5])
    p.add_argument("--lo", type=int, default=3)
    p.add_argument("--hi", type=int, default=15)
    p = sub.add_parser("learner")
    p.add_argument("--tasks", nargs="*")
    p.add_argument("--sizes", nargs="*", type=int, default=[5, 10])
    p.add_argument("--updates", type=int, default=40, help="the run does updates + 1")
    p.add_argument("--skip", type=int, default=2, help="first updates left out (warm-up)")
    p.add_argument("--body", default=None, help="a sample body (default: the task's seeded random body)")
    p.add_argument("--cores", type=int, default=1, help="cores per evaluation of the timed run (its walls; the "
                                                        "CPU figures then leave out the helpers')")
    p.add_argument("--split", choices=("split", "whole"), default=None,
                   help="with several cores, the learner's critic half in the first helper or not (default: as "
                        "ppo.train chooses for the run's length, whole below SPLIT_LEARNER_MIN_UPDATES)")
    p = sub.add_parser("full")
    p.add_argument("--bodies", nargs="*", default=["biped", "random"])
    p.add_argument("--cores", nargs="*", type=int, default=[2])
    p.add_argument("--variants", nargs="*", default=None, help="only these variants (reference, new, new-2cores)")
    p = sub.add_parser("cores")
    p.add_argument("--bodies", nargs="*", default=["biped:Walker-v0:5", "random:Walker-v0:10"],
                   help="NAME:TASK:SIZE; NAME is a sample body or 'random' (the task's seeded random body)")
    p.add_argument("--cores", nargs="*", type=int, default=[2])
    p.add_argument("--updates", type=int, default=100, help="the run does updates + 1")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--eval-interval", type=int, default=10 ** 6,
                   help="evaluation episodes every this many updates (50: the paper's; default: only the last)")
    p.add_argument("--learners", choices=("both", "split", "whole"), default="both",
                   help="the multi-core variants' learner: critic half in the helper, whole, or both")
    p = sub.add_parser("interleaved")
    p.add_argument("--variants", nargs="+", required=True,
                   help="REV@CORES[:split|whole]: ppo.py at git revision REV ('working': this checkout's) on "
                        "CORES cores (the learner split or whole; default: the run's own choice)")
    p.add_argument("--body", default="biped", help="a sample body, or 'random' (the task's seeded random body)")
    p.add_argument("--task", default="Walker-v0")
    p.add_argument("--size", type=int, default=5)
    p.add_argument("--updates", type=int, default=None, help="the run does updates + 1 (default: the paper's 1001)")
    p.add_argument("--warm", action="store_true",
                   help="each variant on several cores first runs a 2-update training, untimed (a worker's earlier "
                        "evaluation: the helpers it keeps are then warm)")
    p = sub.add_parser("halves")
    p.add_argument("--tasks", nargs="*")
    p.add_argument("--sizes", nargs="*", type=int, default=[5, 10])
    p.add_argument("--seconds", type=float, default=6.0, help="per task and size, all three variants together")
    p.add_argument("--chunk", type=int, default=25, help="steps per timed chunk")
    p = sub.add_parser("values")
    p.add_argument("--tasks", nargs="*")
    p.add_argument("--sizes", nargs="*", type=int, default=[5, 10])
    p.add_argument("--calls", type=int, default=50, help="timed updates' worth of value calls per repeat")
    p.add_argument("--repeats", type=int, default=3)
    p = sub.add_parser("native-profile")
    p.add_argument("--tasks", nargs="*")
    p.add_argument("--sizes", nargs="*", type=int, default=[10])
    p.add_argument("--updates", type=int, default=30, help="the run does updates + 1")
    p.add_argument("--delay", type=float, default=12.0,
                   help="seconds before sampling starts (imports, env set-up); keep it well below the run's length")
    p.add_argument("--symbols", action="store_true",
                   help="profile with the simulator built with symbols (.cache/build/simulator-symbols), "
                        "its functions too")
    p.add_argument("--build-symbols", action="store_true", help="build that simulator first (implies --symbols)")
    p = sub.add_parser("floor-builds")
    p.add_argument("--old", required=True, help="the other build: a patched evogym wheel or its simulator_cpp*.so")
    p.add_argument("--new", default="-", help="the build to compare it with (default -: the installed one); a wheel "
                                             "or a .so, e.g. a candidate build before it is installed")
    p.add_argument("--tasks", nargs="*")
    p.add_argument("--sizes", nargs="*", type=int, default=[5, 10])
    p.add_argument("--updates", type=int, default=5, help="the recorded run does updates + 1")
    p.add_argument("--repeats", type=int, default=2)
    p = sub.add_parser("profile")
    p.add_argument("--tasks", nargs="*")
    p.add_argument("--updates", type=int, default=9)
    sub.add_parser("report")
    args = ap.parse_args(argv)
    {"steps": cmd_steps, "marginal": cmd_marginal, "learner": cmd_learner, "full": cmd_full, "cores": cmd_cores,
     "interleaved": cmd_interleaved,
     "native-profile": cmd_native_profile, "profile": cmd_profile, "values": cmd_values,
     "floor-builds": cmd_floor_builds, "halves": cmd_halves,
     "report": cmd_report}[args.cmd](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
