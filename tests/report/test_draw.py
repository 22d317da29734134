"""Voxel pictures in EvoGym's colours, simulator meshes, and headless rollout GIFs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from autorobotist.design.body import Body
from autorobotist.design.ops import sample_body
from autorobotist.design.samples import sample
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.report.draw import H_ACT, RIGID, SOFT, V_ACT, actuator_color, body_image, draw_body
from autorobotist.report.rollout import Gait, object_mesh, render_frames, rollout_gif, simulate, write_gif
from autorobotist.tasks import make_env

TINY_OPEN_LOOP = {"n_structured": 2, "n_random": 0, "cem_iterations": 0, "screen_steps": None, "episode_steps": 40,
                  "frequencies": [4.0]}
# diagonal-only contacts: (0,1)-(1,2) touch at a corner only, so the simulator keeps two points there
RING = Body.from_list([[3, 3, 0, 0, 0], [3, 0, 3, 0, 0], [3, 3, 4, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0]])


def _hex(c: str) -> tuple[int, int, int]:
    return int(c[1:3], 16), int(c[3:5], 16), int(c[5:7], 16)


def test_body_image_uses_evogym_colours() -> None:
    body = Body.from_list([[0, 1, 2], [3, 4, 0], [1, 1, 1]])
    img = body_image(body, cell=10, gap=1)
    assert img.size == (31, 31)
    centre = {(r, c): img.getpixel((c * 10 + 5, r * 10 + 5)) for r in range(3) for c in range(3)}
    assert centre[(0, 0)] == (255, 255, 255)
    assert centre[(0, 1)] == _hex(RIGID) == (38, 38, 38)
    assert centre[(0, 2)] == _hex(SOFT) == (191, 191, 191)
    assert centre[(1, 0)] == _hex(H_ACT) == (253, 142, 62)
    assert centre[(1, 1)] == _hex(V_ACT)


def test_draw_body_to_png_and_axes(tmp_path: Path) -> None:
    out = draw_body(sample("biped"), tmp_path / "sub" / "biped.png", cell=12)
    assert out == tmp_path / "sub" / "biped.png"
    with Image.open(out) as im:
        assert im.size == (61, 61)
    fig = Figure()
    ax = fig.subplots()
    assert draw_body(sample("biped").grid, ax, title="biped") is ax
    assert len(ax.patches) == 25 and ax.get_title() == "biped"
    with pytest.raises(ValueError, match="2-D"):
        body_image([1, 2, 3])


def test_actuator_colour_ramp_follows_evogym() -> None:
    rest = actuator_color(3, 1.0)
    assert rest == _hex(H_ACT)  # entry 49 of the orange ramp
    assert sum(actuator_color(3, 1.4)) > sum(rest) > sum(actuator_color(3, 0.7))  # extended lighter, contracted darker
    assert actuator_color(4, 1.0) == _hex(V_ACT)
    assert actuator_color(4, 5.0) == actuator_color(4, 2.0)  # clipped to the ramp


@pytest.mark.parametrize("task", ["Walker-v0", "Carrier-v0", "BridgeWalker-v0", "Climber-v0"])
def test_object_mesh_replays_simulator_point_order(task: str) -> None:
    rng = np.random.default_rng(0)
    for body in [sample("biped"), sample("tripod"), RING, *(sample_body(5, rng) for _ in range(5))]:
        env = make_env(task, 5, body)
        env.reset(seed=0)
        u = env.unwrapped
        for name, obj in u.world.objects.items():
            pos = u.sim.object_pos_at_time(0, name)
            mesh = object_mesh(obj, pos)
            assert mesh.matched == "creation-order", (task, name)
            assert mesh.corners.max() < pos.shape[1] and len(np.unique(mesh.corners)) == pos.shape[1]
            if name == "robot":
                assert sorted(mesh.types.tolist()) == sorted(v for v in body.grid.flatten().tolist() if v)
        env.close()


def test_simulated_polygons_stay_voxel_shaped() -> None:
    for body in (sample("biped"), RING):
        n_act = int(np.isin(body.grid, (3, 4)).sum())
        gait = Gait(4.0, tuple(np.linspace(0, 3, n_act)))
        traj = simulate("Walker-v0", 5, body, gait.actions(120), seed=0)
        assert traj.steps == 120 and traj.positions["robot"].shape[0] == 121
        polys = np.transpose(traj.positions["robot"], (0, 2, 1))[:, traj.meshes["robot"].corners]  # (T, m, 4, 2)
        edges = np.linalg.norm(polys - np.roll(polys, -1, axis=2), axis=-1)
        assert edges.min() > 0.5 and edges.max() < 1.7  # a wrong corner mapping gives long or zero edges


def test_render_frames_and_gif(tmp_path: Path) -> None:
    body = sample("biped")
    gait = Gait(4.0, tuple(0.0 for _ in range(int(np.isin(body.grid, (3, 4)).sum()))))
    traj = simulate("Walker-v0", 5, body, gait.actions(30), seed=0)
    frames = render_frames(traj, width=320, height=180, stride=10, caption="test gait")
    assert len(frames) == 4 and frames[0].size == (320, 180)  # steps 0, 10, 20, 30
    rgb = np.asarray(frames[-1].convert("RGB"))
    assert (np.abs(rgb.astype(int) - _hex(H_ACT)).sum(axis=-1) < 60).any()  # actuators drawn in orange shades
    assert (rgb == _hex(RIGID)).all(axis=-1).any()
    gif = write_gif(frames, tmp_path / "a.gif", fps=20)
    with Image.open(gif) as im:
        assert im.n_frames == 4 and im.info["duration"] == 50
    with pytest.raises(ValueError):
        write_gif([], tmp_path / "b.gif")


def test_open_loop_rollout_replays_the_fitness(tmp_path: Path) -> None:
    body = sample("biped")
    proto = make_protocol("open-loop", TINY_OPEN_LOOP)
    outcome = proto.evaluate(body, "Walker-v0", 5, 0)
    res = rollout_gif(body, "Walker-v0", 5, tmp_path / "r.gif", protocol="open-loop", params=proto.params(), seed=0,
                      details=outcome.details, progress=False)
    assert res.controller.exact and "protocol's best" in res.controller.label
    assert res.steps == 40 and res.episode_return == pytest.approx(outcome.fitness, abs=1e-9)
    # without stored details the protocol is re-run, with the same result
    again = rollout_gif(body, "Walker-v0", 5, tmp_path / "r2.gif", protocol="open-loop", params=proto.params(),
                        seed=0, details={}, progress=False)
    assert again.episode_return == pytest.approx(outcome.fitness, abs=1e-9)
    with Image.open(res.path) as im:
        assert im.n_frames == 41


def test_rollout_without_stored_controller_is_labelled(tmp_path: Path) -> None:
    res = rollout_gif(sample("crawler"), "Walker-v0", 5, tmp_path / "d.gif", protocol="debug", steps=20,
                      progress=False)
    assert not res.controller.exact and "debug" in res.controller.label and "open-loop gait" in res.controller.label
    assert res.steps == 20 and res.path.exists()
