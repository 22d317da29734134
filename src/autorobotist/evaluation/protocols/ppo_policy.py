"""A saved PPO policy: its bytes (:func:`policy_bytes`), the controller that reads them
(:class:`PolicyController`) and one evaluation episode of it (:func:`run_episode`), shared by the
training loop, its env helpers (:mod:`.ppo_envs`) and the report's rollouts."""

from __future__ import annotations

import io
import json
import math
from typing import Any

import numpy as np

OBS_EPS = 1e-8
"""The observation normaliser's ε: ``sqrt(var + ε)`` (sb3 ``VecNormalize``)."""

clip_floats: Any = getattr(getattr(getattr(np, "_core", None), "umath", None), "clip", np.clip)
"""``np.clip`` for float arrays and float bounds without its Python layer: the ufunc ``np.clip`` calls
(numpy 2's ``_methods._clip``), so the same bits; ``np.clip`` itself where numpy keeps it elsewhere."""


def normalize_obs(obs: np.ndarray, mean: np.ndarray, var: np.ndarray, clip: float) -> np.ndarray:
    """``clip((obs - mean) / sqrt(var + 1e-8), ±clip)``; ``obs`` ``(..., obs_dim)``."""
    return clip_floats((obs - mean) / np.sqrt(var + OBS_EPS), -clip, clip)



def policy_bytes(actor: dict[str, np.ndarray], obs_mean: np.ndarray, obs_var: np.ndarray,
                 meta: dict[str, Any]) -> bytes:
    """A policy as ``.npz`` bytes: the actor's arrays (``actor/<name>``), the frozen observation
    statistics (``obs_mean``, ``obs_var``, shape ``(obs_dim,)``) and ``meta`` (JSON)."""
    buf = io.BytesIO()
    arrays = {f"actor/{k}": v for k, v in actor.items()}
    np.savez_compressed(buf, obs_mean=obs_mean, obs_var=obs_var,
                        meta=np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8), **arrays)
    return buf.getvalue()


class PolicyController:
    """A saved PPO policy as a controller: deterministic mean action, frozen observation normalisation
    and the action offset, exactly as in the evaluation episodes that measured its fitness."""

    #: Largest unpacked policy read (a 5x5 or 10x10 actor is well under 1 MB; a 1.6 MB zip bomb reached 1.6 GB).
    MAX_UNPACKED_BYTES = 64 * 1024 * 1024

    def __init__(self, data: bytes):
        """Read a :func:`policy_bytes` file; anything else (truncated, a zip bomb, pickled objects, missing
        arrays, non-finite weights) is a ValueError saying what is wrong.  Never unpickles."""
        import zipfile
        import zlib

        try:
            with zipfile.ZipFile(io.BytesIO(data)) as zf:
                unpacked = sum(i.file_size for i in zf.infolist())
            if unpacked > self.MAX_UNPACKED_BYTES:
                raise ValueError(f"it would unpack to {unpacked:,} bytes (limit {self.MAX_UNPACKED_BYTES:,})")
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                self.meta: dict[str, Any] = json.loads(z["meta"].tobytes().decode())
                self.obs_mean, self.obs_var = z["obs_mean"], z["obs_var"]
                self.layers = [(z[f"actor/{i}.weight"], z[f"actor/{i}.bias"]) for i in self.meta["actor_layers"]]
                self.mean_w, self.mean_b = z["actor/mean_head.weight"], z["actor/mean_head.bias"]
            self.normalize = bool(self.meta["normalize_observations"])
            self.clip_obs = float(self.meta["clip_obs"])
            self.offset = float(self.meta["action_offset"])
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            raise ValueError(f"not a readable saved policy ({type(exc).__name__}: {str(exc)[:200]})") from None
        arrays = [self.obs_mean, self.obs_var, self.mean_w, self.mean_b, *(a for layer in self.layers for a in layer)]
        if not all(np.issubdtype(a.dtype, np.number) and np.all(np.isfinite(a)) for a in arrays) or not (
                math.isfinite(self.clip_obs) and math.isfinite(self.offset)):
            raise ValueError("the saved policy holds non-finite weights or statistics: it cannot be the controller "
                             "that earned a fitness")

    def policy_action(self, obs: np.ndarray) -> np.ndarray:
        """The policy's mean action (policy space) for one raw observation ``(obs_dim,)``."""
        x = normalize_obs(obs, self.obs_mean, self.obs_var, self.clip_obs) if self.normalize else obs
        h = np.asarray(x, np.float32)
        for w, b in self.layers:
            h = np.tanh(h @ w.T + b)
        return h @ self.mean_w.T + self.mean_b

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The simulator's actuation for one raw observation: ``clip(mean + offset, 0.6, 1.6)``."""
        return np.clip(self.policy_action(obs).astype(np.float64) + self.offset, 0.6, 1.6)


def run_episode(env: Any, controller_bytes: bytes, seed: int) -> tuple[float, int]:
    """One deterministic evaluation episode of the policy ``controller_bytes`` (:func:`policy_bytes`) on
    ``env`` (a :class:`~autorobotist.tasks.fused.FusedEnv`, which applies the action offset) reset with
    ``seed``: the raw return and the number of steps."""
    controller = PolicyController(controller_bytes)
    obs = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated = env.step(controller.policy_action(obs))
        total += float(reward)
        steps += 1
        if terminated or truncated:
            return total, steps
