"""The task registry and the seven tasks at 5×5 and 10×10, on the real simulator with a few steps each."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import load_env_creator

from autorobotist.design import Body, InvalidBodyError, sample_body
from autorobotist.tasks import SIZES, TASKS, UnknownTaskError, get_task, large, make_env, parse_task_id

pytestmark = pytest.mark.filterwarnings("ignore:.*is out of date:DeprecationWarning")

UPSTREAM_EPISODE_STEPS = {
    "Walker-v0": 500,
    "BridgeWalker-v0": 500,
    "Balancer-v0": 600,
    "Carrier-v0": 500,
    "Climber-v0": 400,
    "Jumper-v0": 500,
    "Pusher-v0": 500,
}
N_STEPS = 8


def full_block(size: int) -> Body:
    """A ``size``×``size`` body with every cell filled, cycling through rigid, soft, H and V voxels."""
    return Body(np.add.outer(np.arange(size), np.arange(size)) % 4 + 1)


def bodies(size: int) -> dict[str, Body]:
    return {"block": full_block(size), "random": sample_body(size, np.random.default_rng(100 + size))}


def robot_points(env: gym.Env, name: str = "robot") -> np.ndarray:
    """``(2, k)`` point positions of an object at the current time, in voxels."""
    u = env.unwrapped
    return u.object_pos_at_time(u.get_time(), name) / u.VOXEL_SIZE


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("task", list(TASKS))
def test_env_builds_resets_and_steps(task: str, size: int, capfd: pytest.CaptureFixture[str]) -> None:
    spec = TASKS[task]
    upstream_cls = load_env_creator(gym.spec(task).entry_point)
    rng = np.random.default_rng(0)
    for kind, body in bodies(size).items():
        env = make_env(task, size, body)
        try:
            assert env.spec is not None
            assert env.spec.id == spec.env_id(size) == (task if size == 5 else f"{task}-10x10")
            assert env.spec.max_episode_steps == spec.episode_steps == UPSTREAM_EPISODE_STEPS[task]
            assert isinstance(env.unwrapped, upstream_cls), "10x10 variants must reuse the upstream class"
            obs, _ = env.reset(seed=0)
            assert obs.shape == env.observation_space.shape
            assert env.action_space.shape == (body.n_actuators,)
            for _ in range(N_STEPS):
                action = rng.uniform(0.6, 1.6, env.action_space.shape)
                obs, reward, terminated, truncated, _ = env.step(action)
                assert obs.shape == env.observation_space.shape, kind
                assert np.all(np.isfinite(obs)), kind
                assert np.isfinite(reward), kind
                assert not terminated and not truncated, kind
        finally:
            env.close()
    assert "UNSTABLE" not in capfd.readouterr().out


@pytest.mark.parametrize("task", ["Carrier-v0", "Climber-v0", "Pusher-v0"])
def test_upstream_layout_refuses_a_10x10_block(task: str) -> None:
    body = full_block(10)
    with pytest.raises(ValueError, match="overlaps"):
        gym.make(task, body=body.grid.astype(float), connections=body.connections())


def test_10x10_ids_registered_idempotently() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert large.register() == []
    for name, spec in TASKS.items():
        assert gym.spec(spec.env_id(10)).max_episode_steps == gym.spec(name).max_episode_steps


def test_layout_notes_cover_every_task() -> None:
    assert set(large.LAYOUT_NOTES) == set(TASKS)
    assert all(note.strip() for note in large.LAYOUT_NOTES.values())


def test_shipped_layouts_match_generator() -> None:
    built = large.build_layouts()
    shipped = {p.name: json.loads(p.read_text()) for p in large.LAYOUT_DIR.glob("*.json")}
    assert shipped == built


def test_geometry_relative_to_robot_is_kept() -> None:
    """Objects keep their distance to the robot's right and top edges at both sizes."""
    def edges(task: str, size: int) -> dict[str, float]:
        env = make_env(task, size, full_block(size))
        env.reset(seed=0)
        robot = robot_points(env)
        out = {"robot_right": robot[0].max(), "robot_top": robot[1].max(), "robot_cx": robot[0].mean()}
        if task in ("Carrier-v0", "Pusher-v0"):
            pkg = robot_points(env, "package")
            out |= {"pkg_left": pkg[0].min(), "pkg_right": pkg[0].max(), "pkg_bottom": pkg[1].min()}
        if task == "Climber-v0":
            pipe = robot_points(env, "pipe")
            right_wall = pipe[0][pipe[1] > 2].max() - 1  # left face of the right wall
            out |= {"channel": right_wall - robot[0].min()}
        env.close()
        return out

    for size in SIZES:
        carrier = edges("Carrier-v0", size)
        assert carrier["pkg_bottom"] == pytest.approx(carrier["robot_top"])  # rests on the robot
        assert carrier["pkg_right"] == pytest.approx(carrier["robot_right"])  # flush with its right edge
        pusher = edges("Pusher-v0", size)
        assert pusher["pkg_left"] - pusher["robot_right"] == pytest.approx(2.0)
        climber = edges("Climber-v0", size)
        assert climber["channel"] == pytest.approx(size)  # snug channel
        balancer = edges("Balancer-v0", size)
        assert abs(balancer["robot_cx"] - 17.5) <= 0.5  # centred on the pole (x 17-18)


def test_size_dependent_constants_are_scaled() -> None:
    voxel = large.Carrier10x10.VOXEL_SIZE
    for size, thresh in ((5, 3.0), (10, 4.0)):
        env = make_env("Carrier-v0", size, full_block(size))
        assert env.unwrapped.thresh_height == pytest.approx(thresh * voxel)
        env.close()

    env = make_env("Balancer-v0", 10, full_block(10))
    env.reset(seed=0)
    u = env.unwrapped
    pos = robot_points(env) * voxel  # centre at (17, 8) voxels; height target 7
    down = np.array([[0.0], [voxel]])
    assert u.get_reward(pos, pos - down) == pytest.approx(voxel)  # squatting to the target pays
    assert u.get_reward(pos, pos - 2 * down) == pytest.approx(0.0)  # sinking past it does not
    env.close()


def test_get_task_aliases() -> None:
    walker = TASKS["Walker-v0"]
    for alias in ("Walker-v0", "walker", "WALKER-V0", " Walker ", "walker-v0-10x10", "Walker-v0-5x5"):
        assert get_task(alias) is walker
    assert get_task("bridgewalker") is TASKS["BridgeWalker-v0"]
    assert parse_task_id("Carrier-v0-10x10") == (TASKS["Carrier-v0"], 10)
    assert parse_task_id("pusher") == (TASKS["Pusher-v0"], 5)
    assert [TASKS[n].env_id(10) for n in TASKS] == [f"{n}-10x10" for n in TASKS]


def test_unknown_task_errors_name_the_problem() -> None:
    with pytest.raises(UnknownTaskError) as info:
        get_task("Swimmer-v0")
    assert isinstance(info.value, KeyError)
    message = str(info.value)
    assert message.startswith("unknown task 'Swimmer-v0'")
    assert all(name in message for name in TASKS)
    with pytest.raises(UnknownTaskError, match=r"size 7 is not supported for Walker-v0; sizes: \[5, 10\]"):
        TASKS["Walker-v0"].env_id(7)
    with pytest.raises(UnknownTaskError):
        make_env("Swimmer", 5, full_block(5))


@pytest.mark.parametrize(
    ("grid", "size", "code"),
    [
        (np.full((5, 5), 1), 5, "no_actuator"),
        (np.kron(np.eye(5, dtype=int), 1) * 4, 5, "disconnected"),
        (np.full((5, 5), 4), 10, "wrong_shape"),
        (np.pad(np.full((4, 5), 4), ((0, 1), (0, 0)), constant_values=5), 5, "fixed_voxel"),
    ],
)
def test_make_env_refuses_invalid_body_before_the_simulator(
    grid: np.ndarray, size: int, code: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_simulator(*args: object, **kwargs: object) -> None:
        raise AssertionError("gymnasium.make was called for an invalid body")

    monkeypatch.setattr(gym, "make", no_simulator)
    with pytest.raises(InvalidBodyError) as info:
        make_env("Walker-v0", size, Body(grid))
    assert code in {v.code for v in info.value.violations}
