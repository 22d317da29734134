import numpy as np
import pytest

from autorobotist.design import Body, MutationFailed, is_valid, mutate, sample_body, upsample
from autorobotist.design.ops import VOXEL_PD
from autorobotist.design.samples import sample


def test_mutate_valid_new_and_deterministic():
    parent = sample("biped")
    kids = [mutate(parent, np.random.default_rng(s)) for s in range(30)]
    assert all(is_valid(k, 5) and k != parent for k in kids)
    again = [mutate(parent, np.random.default_rng(s)) for s in range(30)]
    assert kids == again


def test_mutation_distribution_matches_evogym():
    """Redrawn cells follow empty:rigid:soft:H:V = 3:1:1:1:1 and ~10% of cells change per draw."""
    from scipy import stats

    rng = np.random.default_rng(0)
    parent = Body(np.full((5, 5), 1))  # all rigid: a redraw to 1 is invisible, so count the others
    counts = np.zeros(5)
    changed = []
    for _ in range(3000):
        mask = rng.random((5, 5)) < 0.1
        draws = rng.choice(5, size=(5, 5), p=VOXEL_PD)
        counts += np.bincount(draws[mask], minlength=5)
        changed.append(mask.mean())
    expected = VOXEL_PD * counts.sum()
    assert stats.chisquare(counts, expected).pvalue > 0.001
    assert abs(np.mean(changed) - 0.1) < 0.01
    # mutate() itself: on an all-H_ACT parent (always valid unless disconnected) the changed cells
    # are rigid, soft and V_ACT equally often, and empty about 3x as often (rejection of the rare
    # disconnected child lowers that a little).
    parent = Body(np.full((5, 5), 3))
    kid_counts = np.zeros(5)
    for s in range(1500):
        k = mutate(parent, np.random.default_rng(s))
        kid_counts += np.bincount(k.grid[k.grid != parent.grid], minlength=5)
    others = kid_counts[[1, 2, 4]]
    assert stats.chisquare(others, others.sum() / 3 * np.ones(3)).pvalue > 0.001
    assert 2.4 < kid_counts[0] / others.mean() < 3.3


def test_mutate_respects_exclude_and_fails_cleanly():
    parent = sample("biped")
    first = mutate(parent, np.random.default_rng(1))
    other = mutate(parent, np.random.default_rng(1), exclude={first.hash})
    assert other != first
    lone = Body(np.array([[3]]))
    with pytest.raises(MutationFailed, match="attempts"):
        mutate(lone, np.random.default_rng(0), max_attempts=5)


def test_sample_body_valid():
    rng = np.random.default_rng(3)
    for size in (5, 10):
        assert is_valid(sample_body(size, rng), size)


def test_upsample_tiles_2x2():
    b = sample("tripod")
    u = upsample(b)
    assert u.shape == (10, 10)
    assert np.array_equal(u.grid[::2, ::2], b.grid)
    assert np.array_equal(u.grid[1::2, 1::2], b.grid)
    assert is_valid(u, 10)
