"""``open-loop``: fitness of a body under the best periodic actuation found by a small seeded search.

No learning and no observations.  Every actuator ``i`` follows

    a_i(t) = clip(centre + amplitude · sin(2π · f · t / T + φ_i), low, high)

where ``t`` is the env step index, ``T = time_unit_steps`` (frequencies are cycles per ``T`` env
steps), ``f`` is shared by all actuators, ``φ_i`` is the actuator's phase and ``[low, high]`` are
the env's action bounds (``[0.6, 1.6]`` in EvoGym).  Phases are kept relative to the first
actuator (``φ_0 = 0``): a global phase shift only moves the start of the gait.

The search, top to bottom in :meth:`OpenLoopProtocol.evaluate`:

1. **Candidates**: structured gaits (:data:`GAITS`: travelling waves by column / row, in phase,
   alternating columns / rows, left vs right half, horizontal vs vertical actuators in anti-phase or
   quadrature) at each of ``frequencies``, then ``n_random`` uniformly random phase vectors at
   randomly chosen listed frequencies.  Duplicates (equal relative phases and frequency, common for
   bodies with few actuators or a single actuator column) are simulated once.
2. **Screening**: each candidate runs one episode of ``screen_steps`` steps.
3. **Refinement**: ``cem_iterations`` rounds of the cross-entropy method around the best
   candidates: ``cem_population`` samples of (relative phases, log frequency) from a Gaussian whose
   mean / spread are refit to the ``cem_elites`` best candidates seen so far (phases averaged on the
   circle), also at ``screen_steps``.
4. **Final**: the ``n_final`` best distinct candidates run one full episode of ``episode_steps``
   steps (None = the task's episode length from the gymnasium spec).  Fitness = the best final
   episode return.  An episode that terminates early (goal reached, or the simulation went unstable,
   which EvoGym penalises by -3) counts with the return it collected.

With ``screen_steps=None`` there is no separate final stage: every candidate runs the full episode
and the fitness is the best return over all of them.

Budget (defaults, 5×5 Walker body): 11 gaits × 2 frequencies + 8 random = 30 screening episodes
× 75 steps, 4 CEM rounds × 10 samples × 75 steps, 3 final episodes × 500 steps = 6,750 env steps,
about 12 s on one core at ~570 steps/s (bodies with few actuators dedupe to fewer).  Tuned on 8
Walker bodies: at a fixed ~7k-step budget, more CEM rounds on short screening episodes beat longer
screening (100-150 steps) or fewer rounds; a periodic gait reaches its steady speed within a few
periods, so 75 steps rank candidates well enough, and the final stage always reports full-length
returns, so the fitness has the same scale as the ``paper`` protocol's evaluation returns.

Everything is deterministic given (body, task, size, seed): the candidate set and CEM samples come
from ``numpy.random.default_rng(seed)`` and the EvoGym simulation is deterministic.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from autorobotist.design.body import ACTUATORS, Body, Voxel
from autorobotist.evaluation.protocols.base import FitnessProtocol, Outcome

TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------------------------------------
# Structured gaits: each maps the actuator table to a phase vector (radians), shape (n_act,).
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Actuators:
    """The body's actuators in the env's action order (row-major over the grid, top row first).

    ``rows``, ``cols`` and ``types`` have shape ``(n_act,)``; ``width`` / ``height`` are the
    body's bounding-box extent in voxels (all voxels, not only actuators) and ``col0`` / ``row0`` its
    top-left corner.
    """

    rows: np.ndarray
    cols: np.ndarray
    types: np.ndarray
    width: int
    height: int
    col0: int
    row0: int

    @classmethod
    def of(cls, body: Body) -> Actuators:
        grid = body.grid
        cells = np.argwhere(np.isin(grid, ACTUATORS))
        filled = np.argwhere(grid != 0)
        r0, c0 = filled.min(axis=0)
        r1, c1 = filled.max(axis=0)
        return cls(
            rows=cells[:, 0].astype(float),
            cols=cells[:, 1].astype(float),
            types=grid[cells[:, 0], cells[:, 1]].astype(int),
            width=int(c1 - c0 + 1),
            height=int(r1 - r0 + 1),
            col0=int(c0),
            row0=int(r0),
        )

    @property
    def n(self) -> int:
        return len(self.types)


def _wave_cols(a: Actuators, direction: float) -> np.ndarray:
    # sin(ωt - k·c) peaks later for larger c: the wave travels to the right for direction = +1.
    return -direction * TWO_PI * (a.cols - a.col0) / a.width


def _wave_rows(a: Actuators, direction: float) -> np.ndarray:
    return -direction * TWO_PI * (a.rows - a.row0) / a.height


def _is_v(a: Actuators) -> np.ndarray:
    return (a.types == Voxel.V_ACT).astype(float)


GAITS: dict[str, Callable[[Actuators], np.ndarray]] = {
    "wave-right": lambda a: _wave_cols(a, +1.0),
    "wave-left": lambda a: _wave_cols(a, -1.0),
    "h-leads-v": lambda a: -0.5 * math.pi * _is_v(a),
    "v-leads-h": lambda a: +0.5 * math.pi * _is_v(a),
    "in-phase": lambda a: np.zeros(a.n),
    "alternate-columns": lambda a: math.pi * (a.cols % 2),
    "halves": lambda a: math.pi * ((a.cols - a.col0) >= a.width / 2.0),
    "hv-antiphase": lambda a: math.pi * _is_v(a),
    "alternate-rows": lambda a: math.pi * (a.rows % 2),
    "wave-down": lambda a: _wave_rows(a, +1.0),
    "wave-up": lambda a: _wave_rows(a, -1.0),
}
"""Structured gaits in priority order (``n_structured`` keeps the first ones)."""


def _wrap(phi: np.ndarray) -> np.ndarray:
    """Wrap angles to [-π, π)."""
    return (np.asarray(phi, dtype=float) + math.pi) % TWO_PI - math.pi


def _relative(phases: np.ndarray) -> np.ndarray:
    """Phases relative to the first actuator, wrapped to [-π, π): shape (n_act,)."""
    phases = np.asarray(phases, dtype=float)
    return _wrap(phases - phases[0])


# ---------------------------------------------------------------------------------------------
# Config
# ---------------------------------------------------------------------------------------------
#: EvoGym's actuator action bounds (every task): ``centre`` must lie within them.
ACTION_BOUNDS = (0.6, 1.6)


MAX_COUNT = 100_000
"""Largest value of an open-loop count (gaits, CEM sizes, episode steps): bounded so a typo cannot run forever."""


@dataclass
class OpenLoopConfig:
    gaits: tuple[str, ...] = tuple(GAITS)
    """Structured gaits to try, by name (see :data:`GAITS`), each at every frequency."""
    frequencies: tuple[float, ...] = (4.0, 7.0)
    """Shared actuation frequencies, in cycles per ``time_unit_steps`` env steps (4 and 7 cycles
    per 100 steps = periods of 25 and ~14 steps, where 5×5 walkers move best)."""
    n_structured: int | None = None
    """Keep only the first this many structured candidates (gait-major, frequency-minor order);
    None = all ``len(gaits) × len(frequencies)``."""
    n_random: int = 8
    """Random candidates: i.i.d. uniform phases, frequency drawn from ``frequencies``."""
    cem_iterations: int = 4
    """Cross-entropy refinement rounds after screening (0 = none)."""
    cem_population: int = 10
    """Samples per cross-entropy round."""
    cem_elites: int = 3
    """Best candidates (over everything seen so far) the sampling distribution is refit to."""
    cem_phase_std: float = 0.6
    """Initial standard deviation of the relative phases in the first round (radians)."""
    cem_log_freq_std: float = 0.2
    """Initial standard deviation of the natural log of the frequency in the first round."""
    screen_steps: int | None = 75
    """Episode length for screening and refinement; None = screen at ``episode_steps`` (then every
    candidate is a full episode and there is no final stage)."""
    n_final: int = 3
    """Best distinct screened candidates re-run for a full episode (only with ``screen_steps``)."""
    episode_steps: int | None = None
    """Length of the episodes that give the fitness; None = the task's full episode length (the
    gymnasium spec's ``max_episode_steps``)."""
    centre: float | None = None
    """Centre of the sine, in action units; None = the middle of the env's action bounds (1.1)."""
    amplitude: float | None = None
    """Amplitude of the sine; None = half the width of the action bounds (0.5)."""
    time_unit_steps: int = 100
    """T in the actuation formula: frequencies are cycles per this many env steps."""

    def __post_init__(self) -> None:
        self.gaits = tuple(str(g) for g in self.gaits)
        self.frequencies = tuple(float(f) for f in self.frequencies)
        unknown = [g for g in self.gaits if g not in GAITS]
        if unknown:
            raise ValueError(f"open-loop: unknown gait(s) {unknown}; known: {list(GAITS)}")
        if not self.frequencies or any(not (f > 0 and math.isfinite(f)) for f in self.frequencies):
            raise ValueError(f"open-loop: frequencies must be positive numbers, got {list(self.frequencies)}")
        for name in ("n_random", "cem_iterations", "cem_population", "cem_elites", "n_final"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"open-loop: {name} must be >= 0, got {getattr(self, name)}")
        for name in ("n_structured", "screen_steps", "episode_steps"):
            value = getattr(self, name)
            if value is not None and int(value) < 1:
                raise ValueError(f"open-loop: {name} must be >= 1 or None, got {value}")
        if self.time_unit_steps < 1:
            raise ValueError(f"open-loop: time_unit_steps must be >= 1, got {self.time_unit_steps}")
        for name in ("n_random", "cem_iterations", "cem_population", "cem_elites", "n_final", "n_structured",
                     "screen_steps", "episode_steps", "time_unit_steps"):
            value = getattr(self, name)
            if value is not None and int(value) > MAX_COUNT:  # n_random=10**23 ran until killed
                raise ValueError(f"open-loop: {name} must be at most {MAX_COUNT:,}, got {value:.3g}")
        if self.cem_iterations and (self.cem_population < 1 or self.cem_elites < 1):
            raise ValueError("open-loop: cem_population and cem_elites must be >= 1 when cem_iterations > 0")
        if self.n_final < 1 and self.screen_steps is not None:
            raise ValueError("open-loop: n_final must be >= 1 when screening with screen_steps")
        for name in ("cem_phase_std", "cem_log_freq_std", "centre", "amplitude"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"open-loop: {name} must be a finite number, got {value!r}")
        for name in ("cem_phase_std", "cem_log_freq_std"):
            if getattr(self, name) < 0:
                raise ValueError(f"open-loop: {name} must be >= 0, got {getattr(self, name)}")
        lo, hi = ACTION_BOUNDS
        if self.centre is not None and not lo <= self.centre <= hi:
            raise ValueError(f"open-loop: centre must lie within the action bounds [{lo}, {hi}], got {self.centre}")
        if self.amplitude is not None and not 0 <= self.amplitude <= hi - lo:
            raise ValueError(f"open-loop: amplitude must be in [0, {hi - lo:g}] (the width of the action "
                             f"bounds), got {self.amplitude}")


# ---------------------------------------------------------------------------------------------
# The protocol
# ---------------------------------------------------------------------------------------------
@dataclass
class _Candidate:
    label: str
    phases: np.ndarray  # (n_act,) radians, relative to actuator 0
    frequency: float
    screen_return: float = float("nan")
    final_return: float = float("nan")


class OpenLoopProtocol(FitnessProtocol):
    """Best return of a periodic open-loop gait over a seeded candidate search (module docstring)."""

    name = "open-loop"
    summary = "no learning: the best periodic open-loop gait found by a seeded search (not PPO)"
    Config = OpenLoopConfig

    def evaluate(self, body: Body, task: str, size: int, seed: int) -> Outcome:
        from autorobotist.tasks.envs import make_env

        cfg: OpenLoopConfig = self.config
        t_start, cpu_start = time.perf_counter(), time.process_time()
        rng = np.random.default_rng(seed)
        env = make_env(task, size, body)
        try:
            act = Actuators.of(body)
            low = np.asarray(env.action_space.low, dtype=float)
            high = np.asarray(env.action_space.high, dtype=float)
            if low.shape != (act.n,):
                raise RuntimeError(
                    f"open-loop: the env has {low.shape} actions but the body has {act.n} actuators"
                )
            centre = cfg.centre if cfg.centre is not None else float(np.mean((low + high) / 2.0))
            amplitude = cfg.amplitude if cfg.amplitude is not None else float(np.mean((high - low) / 2.0))
            full_steps = int(cfg.episode_steps or env.spec.max_episode_steps)
            screen_steps = min(int(cfg.screen_steps), full_steps) if cfg.screen_steps else full_steps
            screening = screen_steps < full_steps
            f_lo, f_hi = min(cfg.frequencies) / 2.0, max(cfg.frequencies) * 2.0

            env_steps = 0
            seen: dict[tuple, _Candidate] = {}
            log: list[dict[str, Any]] = []

            def rollout(cand: _Candidate, steps: int) -> float:
                """One episode of ``steps`` steps (fewer if it terminates); returns its return."""
                nonlocal env_steps
                t = np.arange(steps, dtype=float)[:, None]
                actions = np.clip(
                    centre
                    + amplitude
                    * np.sin(TWO_PI * cand.frequency * t / cfg.time_unit_steps + cand.phases[None, :]),
                    low,
                    high,
                )  # (steps, n_act)
                env.reset(seed=seed)
                total = 0.0
                for k in range(steps):
                    _, reward, terminated, truncated, _ = env.step(actions[k])
                    total += float(reward)
                    if terminated or truncated:
                        break
                env_steps += k + 1
                return total

            def try_candidate(label: str, phases: np.ndarray, frequency: float, stage: str) -> _Candidate:
                """Screen a candidate unless an identical one has already been simulated."""
                phases = _relative(phases)
                frequency = float(np.clip(frequency, f_lo, f_hi))
                key = (round(frequency, 6), *np.round(phases, 4).tolist())
                if key in seen:
                    return seen[key]
                cand = _Candidate(label, phases, frequency)
                cand.screen_return = rollout(cand, screen_steps)
                if not screening:
                    cand.final_return = cand.screen_return
                seen[key] = cand
                log.append({"stage": stage, "label": label, "frequency": round(frequency, 4),
                            "return": cand.screen_return})
                return cand

            def ranked() -> list[_Candidate]:
                """Best screening return first; stable (ties keep discovery order); NaN ranks last."""
                return sorted(seen.values(), key=lambda c: -np.nan_to_num(c.screen_return, nan=-np.inf))

            # 1-2. structured and random candidates, screened
            structured = [(g, f) for g in cfg.gaits for f in cfg.frequencies]
            if cfg.n_structured is not None:
                structured = structured[: cfg.n_structured]
            for gait, freq in structured:
                try_candidate(gait, GAITS[gait](act), freq, "structured")
            for i in range(cfg.n_random):
                phases = rng.uniform(0.0, TWO_PI, size=act.n)
                freq = float(rng.choice(np.asarray(cfg.frequencies)))
                try_candidate(f"random-{i}", phases, freq, "random")

            # 3. cross-entropy refinement of (relative phases, log frequency)
            phase_std = np.full(act.n, cfg.cem_phase_std)
            phase_std[0] = 0.0
            logf_std = cfg.cem_log_freq_std
            for it in range(cfg.cem_iterations):
                elites = ranked()[: cfg.cem_elites]
                if not elites:
                    break
                elite_phases = np.stack([c.phases for c in elites])  # (k, n_act)
                mean_phase = np.angle(np.exp(1j * elite_phases).mean(axis=0))
                elite_logf = np.log([c.frequency for c in elites])
                mean_logf = float(elite_logf.mean())
                if it > 0 and len(elites) > 1:  # refit the spread, floored so the search keeps moving
                    dev = _wrap(elite_phases - mean_phase[None, :])
                    phase_std = np.maximum(np.sqrt((dev**2).mean(axis=0)), 0.1)
                    phase_std[0] = 0.0
                    logf_std = max(float(elite_logf.std()), 0.05)
                for j in range(cfg.cem_population):
                    phases = mean_phase + phase_std * rng.standard_normal(act.n)
                    freq = math.exp(mean_logf + logf_std * float(rng.standard_normal()))
                    try_candidate(f"cem-{it}-{j}", phases, freq, "cem")

            # 4. final full-length episodes of the best distinct candidates
            if screening:
                for cand in ranked()[: cfg.n_final]:
                    cand.final_return = rollout(cand, full_steps)
                    log.append({"stage": "final", "label": cand.label,
                                "frequency": round(cand.frequency, 4), "return": cand.final_return})
            finals = [c for c in seen.values() if not math.isnan(c.final_return)]
            best = max(finals, key=lambda c: c.final_return)
        finally:
            env.close()

        details = self.record(seed)
        details.update(
            {
                "env_steps": env_steps,
                "episode_steps": full_steps,
                "screen_steps": screen_steps if screening else None,
                "n_candidates": len(seen),
                "best": {
                    "label": best.label,
                    "frequency": best.frequency,
                    "phases": [float(p) for p in best.phases],
                    "screen_return": best.screen_return,
                    "return": best.final_return,
                },
                "action": {"centre": centre, "amplitude": amplitude, "time_unit_steps": cfg.time_unit_steps},
                "candidates": log,
                "wall_s": round(time.perf_counter() - t_start, 3),
                "cpu_s": round(time.process_time() - cpu_start, 3),
            }
        )
        return Outcome(float(best.final_return), env_steps, details)
