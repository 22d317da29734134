"""Body operators: EvoGym-style mutation, random sampling and 2×2 tiling upsampling."""

from __future__ import annotations

import numpy as np

from autorobotist.design.body import Body
from autorobotist.design.validity import is_valid

# EvoGym's mutation / sampling distribution over (empty, rigid, soft, H, V): empty is 3x as likely
# as each other type (0.6 : 0.2 : 0.2 : 0.2 : 0.2, normalised).
VOXEL_PD = np.array([0.6, 0.2, 0.2, 0.2, 0.2]) / 1.4
MUTATION_RATE = 0.1
MAX_ATTEMPTS = 50


class MutationFailed(RuntimeError):
    """No valid child was found within the attempt cap."""


def mutate(
    body: Body,
    rng: np.random.Generator,
    rate: float = MUTATION_RATE,
    max_attempts: int = MAX_ATTEMPTS,
    exclude: set[str] | None = None,
) -> Body:
    """EvoGym mutation: every voxel is redrawn from :data:`VOXEL_PD` with probability ``rate``.

    Draws are rejected until the child is feasible, differs from the parent and (when given) its
    hash is not in ``exclude``.  Raises :class:`MutationFailed` after ``max_attempts``.
    """
    n_rows, n_cols = body.shape
    for _ in range(max_attempts):
        mask = rng.random((n_rows, n_cols)) < rate
        draws = rng.choice(5, size=(n_rows, n_cols), p=VOXEL_PD)
        child = Body(np.where(mask, draws, body.grid))
        if child == body or not is_valid(child):
            continue
        if exclude is not None and child.hash in exclude:
            continue
        return child
    raise MutationFailed(f"no valid new child of {body.hash} after {max_attempts} attempts at rate {rate}")


def sample_body(size: int, rng: np.random.Generator, max_attempts: int = 10_000) -> Body:
    """Random feasible body as EvoGym's ``sample_robot``: i.i.d. voxels from :data:`VOXEL_PD`."""
    for _ in range(max_attempts):
        child = Body(rng.choice(5, size=(size, size), p=VOXEL_PD))
        if is_valid(child):
            return child
    raise MutationFailed(f"no valid random {size}x{size} body in {max_attempts} draws")


def sample_new_body(size: int, rng: np.random.Generator, seen: set[str]) -> Body:
    """A random feasible body (:func:`sample_body`) whose hash is not in ``seen``; adds it to ``seen``."""
    while True:
        b = sample_body(size, rng)
        if b.hash not in seen:
            seen.add(b.hash)
            return b


def upsample(body: Body, factor: int = 2) -> Body:
    """Tile every voxel into a ``factor``×``factor`` block: ``(n, n)`` → ``(factor·n, factor·n)``."""
    if factor < 1:
        raise ValueError(f"upsampling factor must be >= 1, got {factor}")
    return Body(np.kron(body.grid, np.ones((factor, factor), dtype=np.int8)))
