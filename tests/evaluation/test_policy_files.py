"""Kept policy files are read defensively (issue 21, Lows): a damaged one is named, never run or unpickled."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest

from autorobotist.cli.main import main
from autorobotist.evaluation.protocols.ppo import PolicyController, policy_bytes
from autorobotist.store.run import RunStore, ranked_records

META = {"actor_layers": [0], "normalize_observations": True, "clip_obs": 10.0, "action_offset": 1.0}


def _policy(weight: float = 0.1, **meta) -> bytes:
    actor = {"0.weight": np.full((4, 3), weight, np.float32), "0.bias": np.zeros(4, np.float32),
             "mean_head.weight": np.full((2, 4), 0.2, np.float32), "mean_head.bias": np.zeros(2, np.float32)}
    return policy_bytes(actor, np.zeros(3), np.ones(3), {**META, **meta})


def _bomb() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("obs_mean.npy", b"\x00" * (PolicyController.MAX_UNPACKED_BYTES + 1))
    return buf.getvalue()


def _pickled() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, meta=np.array([{"a": 1}], dtype=object), obs_mean=np.zeros(3), obs_var=np.ones(3))
    return buf.getvalue()


def test_a_good_policy_loads_and_acts() -> None:
    ctrl = PolicyController(_policy())
    assert ctrl(np.zeros(3)).shape == (2,)


@pytest.mark.parametrize("data, why", [
    (_policy(float("nan")), "non-finite"), (_policy(float("inf")), "non-finite"),
    (_policy(clip_obs=float("nan")), "non-finite"), (_policy()[:-50], "not a readable saved policy"),
    (b"PK\x03\x04" + b"\x00" * 64, "not a readable saved policy"), (b"", "not a readable saved policy"),
    (_bomb(), "would unpack to"), (_pickled(), "not a readable saved policy"),
    (_policy(actor_layers=[7]), "not a readable saved policy"),
])
def test_damaged_policies_are_a_value_error(data, why) -> None:
    with pytest.raises(ValueError, match=why):
        PolicyController(data)


def test_rollout_names_a_damaged_kept_policy(tmp_path, capsys) -> None:
    run = tmp_path / "r"
    assert main(["run", "--task", "walker", "--budget", "10", "--pop-size", "5", "--protocol", "debug", "--method",
                 "ga", "--executor", "inline", "--quiet", "--no-cache", "--out", str(run)]) == 0
    with RunStore.open(run, readonly=True) as s:
        best = ranked_records(s.evaluations())[0]
    (run / "policies").mkdir()
    kept = run / "policies" / f"{best.body_hash}.npz"
    kept.write_bytes(_policy(float("nan")))
    capsys.readouterr()
    assert main(["rollout", str(run), "-o", str(tmp_path / "x.gif"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(kept) in err and "non-finite" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.gif").exists()
