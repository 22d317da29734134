"""`autorobotist evaluate` and `autorobotist tasks` on the real simulator."""

import json

import pytest

from autorobotist.cli.main import main
from autorobotist.design.samples import sample

TINY = ["--param", "n_structured=2", "--param", "n_random=0", "--param", "cem_iterations=0",
        "--param", "screen_steps=null", "--param", "episode_steps=30", "--param", "frequencies=[4.0]"]


@pytest.fixture
def body_files(tmp_path):
    b = sample("biped")
    paths = {}
    for ext in ("json", "npz", "txt"):
        p = tmp_path / f"biped.{ext}"
        b.save(p)
        paths[ext] = p
    return paths


def test_evaluate_json_then_cached(body_files, capsys):
    argv = ["evaluate", "--task", "Walker-v0", "--size", "5", "--body", str(body_files["json"]),
            "--protocol", "open-loop", *TINY, "--seed", "0", "--json"]
    assert main(argv) == 0
    first = json.loads(capsys.readouterr().out)
    for key in ("fitness", "protocol", "seed", "cached"):
        assert key in first
    assert first["protocol"] == "open-loop" and first["cached"] is False
    assert isinstance(first["fitness"], float)
    assert main(argv) == 0
    second = json.loads(capsys.readouterr().out)
    assert second["cached"] is True and second["fitness"] == first["fitness"]
    # the same body from .npz and text gives the same (cached) fitness
    for ext in ("npz", "txt"):
        argv2 = [*argv]
        argv2[argv2.index("--body") + 1] = str(body_files[ext])
        assert main(argv2) == 0
        assert json.loads(capsys.readouterr().out)["fitness"] == first["fitness"]


def test_evaluate_plain_output(body_files, capsys):
    assert main(["evaluate", "--task", "Pusher-v0", "--body", str(body_files["txt"]), "--protocol",
                 "open-loop", *TINY, "--no-cache", "--inline"]) == 0
    assert "fitness" in capsys.readouterr().out


@pytest.mark.parametrize(
    "content, message",
    [
        ('{"body": [[0, 0], [0, 0]]}', "wrong_shape"),
        ('{"body": [[3,3,3,3,3],[3,3,3,3,3],[3,3,5,3,3],[3,3,3,3,3],[3,3,3,3,3]]}', "fixed_voxel"),
        ('{"body": [[3,0,0,0,3],[0,0,0,0,0],[0,0,0,0,0],[0,0,0,0,0],[0,0,0,0,0]]}', "disconnected"),
        ('{"body": [[1,1,1,1,1],[1,1,1,1,1],[1,1,1,1,1],[1,1,1,1,1],[1,1,1,1,1]]}', "no_actuator"),
        ("{not json", "invalid JSON"),
    ],
)
def test_evaluate_bad_bodies(tmp_path, capsys, content, message):
    p = tmp_path / "b.json"
    p.write_text(content)
    assert main(["evaluate", "--task", "Walker-v0", "--body", str(p)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_evaluate_unknown_task_and_missing_file(tmp_path, capsys):
    assert main(["evaluate", "--task", "Swimmer-v0", "--body", "x.json"]) == 2
    assert "unknown task" in capsys.readouterr().err
    assert main(["evaluate", "--task", "Walker-v0", "--body", str(tmp_path / "none.json")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_tasks_listing(capsys):
    assert main(["tasks", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == ["Walker-v0", "BridgeWalker-v0", "Balancer-v0", "Carrier-v0",
                                         "Climber-v0", "Jumper-v0", "Pusher-v0"]
    assert rows[3]["env_ids"]["10"] == "Carrier-v0-10x10"
    assert main(["tasks"]) == 0
    assert "Pusher-v0-10x10" in capsys.readouterr().out
    assert main(["tasks", "--protocols", "--json"]) == 0
    protos = json.loads(capsys.readouterr().out)
    assert {"open-loop", "debug"} <= set(protos)
    assert "NOT a fitness" in protos["debug"]["summary"] and "not PPO" in protos["open-loop"]["summary"]
    assert protos["paper"]["version"] == 2 and protos["paper"]["params"]["action_offset"] == 1.0
