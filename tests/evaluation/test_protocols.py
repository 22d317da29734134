"""Fitness protocols on the real simulator with tiny budgets (PPO: ``test_ppo.py``)."""

import json
import math

import numpy as np
import pytest

from autorobotist.design.body import Body
from autorobotist.design.samples import sample
from autorobotist.evaluation.protocols import PROTOCOLS, FitnessProtocol, Outcome, make_protocol
from autorobotist.evaluation.protocols.open_loop import GAITS, Actuators
from autorobotist.evaluation.types import canonical_json

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

# ~550 env steps per evaluation: 3 gaits + 2 random + 2 CEM samples x 50 steps, 1 final x 200 steps
TINY_OPEN_LOOP = {
    "gaits": ["wave-right", "wave-left", "in-phase"],
    "frequencies": [4.0],
    "n_random": 2,
    "cem_iterations": 1,
    "cem_population": 2,
    "screen_steps": 50,
    "n_final": 1,
    "episode_steps": 200,
}
RECORD_KEYS = {"protocol", "params", "seed", "versions", "cpu", "env_steps"}


def single_voxel() -> Body:
    g = np.zeros((5, 5), dtype=np.int8)
    g[4, 2] = 3
    return Body(g)


def test_builtin_protocols_are_registered():
    assert {"open-loop", "paper", "ppo-short"} <= set(PROTOCOLS)
    assert isinstance(make_protocol("open-loop"), FitnessProtocol)


# ----- open-loop ---------------------------------------------------------------------------------
def test_open_loop_is_deterministic_and_records_how():
    proto = make_protocol("open-loop", TINY_OPEN_LOOP)
    a = proto.evaluate(sample("biped"), "Walker-v0", 5, seed=0)
    b = make_protocol("open-loop", TINY_OPEN_LOOP).evaluate(sample("biped"), "Walker-v0", 5, seed=0)
    assert isinstance(a, Outcome) and math.isfinite(a.fitness)
    assert a.fitness == b.fitness and a.details["candidates"] == b.details["candidates"]
    assert set(a.details) >= RECORD_KEYS
    assert a.details["protocol"] == "open-loop" and a.details["seed"] == 0
    assert a.details["params"] == proto.params() and "evogym" in a.details["versions"]
    assert a.env_steps == a.details["env_steps"] == 7 * 50 + 200
    assert a.fitness == a.details["best"]["return"]
    json.dumps(a.details)  # JSON-able


def test_open_loop_seed_drives_only_the_random_candidates():
    proto = make_protocol("open-loop", TINY_OPEN_LOOP)
    runs = [proto.evaluate(sample("biped"), "Walker-v0", 5, seed=s).details["candidates"] for s in (0, 1)]
    structured = [[c for c in r if c["stage"] == "structured"] for r in runs]
    random = [[c["return"] for c in r if c["stage"] == "random"] for r in runs]
    assert structured[0] == structured[1] and len(structured[0]) == 3
    assert random[0] != random[1]


def test_open_loop_walker_beats_a_single_voxel():
    proto = make_protocol("open-loop", TINY_OPEN_LOOP)
    walker = proto.evaluate(sample("biped"), "Walker-v0", 5, seed=0)
    lone = proto.evaluate(single_voxel(), "Walker-v0", 5, seed=0)
    assert walker.fitness > lone.fitness + 0.3
    # one actuator: every phase vector is the same gait, so only distinct frequencies are simulated
    assert lone.details["n_candidates"] < walker.details["n_candidates"]


def test_open_loop_without_screening_runs_full_episodes():
    params = {**TINY_OPEN_LOOP, "screen_steps": None, "n_random": 0, "cem_iterations": 0, "episode_steps": 60}
    out = make_protocol("open-loop", params).evaluate(sample("biped"), "Walker-v0", 5, seed=0)
    returns = [c["return"] for c in out.details["candidates"]]
    assert len(returns) == 3 and out.fitness == max(returns)
    assert out.env_steps == 3 * 60 and out.details["screen_steps"] is None


def test_gaits_give_one_phase_per_actuator():
    act = Actuators.of(sample("tripod"))
    assert act.n == sample("tripod").n_actuators
    for name, gait in GAITS.items():
        phases = gait(act)
        assert phases.shape == (act.n,), name
        assert np.all(np.isfinite(phases)), name


def test_open_loop_params_round_trip_through_json():
    proto = make_protocol("open-loop", {"frequencies": (3.0, 5.0)})
    again = make_protocol("open-loop", json.loads(canonical_json(proto.params())))
    assert canonical_json(again.params()) == canonical_json(proto.params())


# ----- errors ----------------------------------------------------------------------------------
def test_unknown_protocol_is_named():
    with pytest.raises(ValueError, match=r"unknown protocol 'nope'.*open-loop"):
        make_protocol("nope")


@pytest.mark.parametrize(
    ("name", "params", "pattern"),
    [
        ("open-loop", {"bogus": 1}, "no parameter.*bogus"),
        ("ppo-short", {"learning_rat": 1e-3}, "no parameter.*learning_rat"),
        ("open-loop", {"gaits": ["moonwalk"]}, "unknown gait.*moonwalk"),
        ("open-loop", {"frequencies": [0.0]}, "frequencies must be positive"),
        ("ppo-short", {"batch_size": 4096}, "batch_size 4096 must divide"),
        ("ppo-short", {"lr_schedule": "cosine"}, "lr_schedule"),
    ],
)
def test_bad_params_name_the_problem(name, params, pattern):
    with pytest.raises(ValueError, match=pattern):
        make_protocol(name, params)
