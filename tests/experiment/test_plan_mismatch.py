"""A run folder matches its planned configuration across what a run settles or records by itself."""

from autorobotist.experiment.plan import _config_mismatch
from autorobotist.run.config import RunConfig


def _cfg(**options) -> RunConfig:
    return RunConfig("Walker-v0", 5, "auto", 50, "debug", {}, 0, 25, options)


def test_a_bare_openai_plan_matches_the_model_its_preflight_stored():
    stored = _cfg(llm="openai:qwen2.5-7b-instruct", llm_host="127.0.0.1:8000", llm_context=8192).to_dict()
    assert _config_mismatch(_cfg(llm="openai"), stored) == []
    assert _config_mismatch(_cfg(llm="openai:other"), stored) != []


def test_a_run_stored_without_a_profile_is_neither_profile():
    """Without a profile a run has the agent's defaults: auto+ without fold_duplicates."""
    stored = _cfg(llm="offline").to_dict()
    assert _config_mismatch(_cfg(llm="offline"), stored) == []
    assert _config_mismatch(_cfg(llm="offline", profile="auto+"), stored) != []
    assert _config_mismatch(_cfg(llm="offline", profile="paper"), stored) != []


def test_endpoint_settings_are_this_session_s():
    stored = _cfg(llm="offline", llm_options={"timeout_s": 60.0}).to_dict()
    assert _config_mismatch(_cfg(llm="offline", llm_options={"timeout_s": 5.0, "context_tokens": 4096}), stored) == []
