"""What answered an agent's calls, in words (``llm/describe.py``): the text the tables, CSVs and legends show."""

import pytest

from autorobotist.llm.describe import (
    MODEL_NOT_RECORDED,
    NOT_RECORDED,
    AgentSetup,
    agent_setup,
    describe_backend,
    prompt_set_name,
    public_host,
)
from autorobotist.llm.offline import OFFLINE_LABEL


@pytest.mark.parametrize(("spec", "host", "label", "want"), [
    ("offline", None, None, OFFLINE_LABEL),
    ("OFFLINE", None, "offline heuristic — no language model", OFFLINE_LABEL),
    ("openai:qwen2.5-7b-instruct", "127.0.0.1:8000", None, "openai:qwen2.5-7b-instruct via 127.0.0.1:8000"),
    ("openai:gpt-5.5", None, None, "openai:gpt-5.5"),
    # no llm_host option: the host comes from the recorded label (its URL's path dropped)
    ("openai:qwen", None, "qwen via http://10.0.0.5:8000/v1", "openai:qwen via 10.0.0.5:8000"),
    ("openai:gpt-5.5", None, "gpt-5.5 via the OpenAI API", "openai:gpt-5.5 via the OpenAI API"),
    # a spec naming no model: the recorded label's model, else said to be unknown
    ("openai", "gpu-box:8000", "served-model via http://gpu-box:8000/v1", "openai:served-model via gpu-box:8000"),
    ("openai", None, None, f"openai ({MODEL_NOT_RECORDED})"),
    ("replay:runs/a", None, "replay of qwen via http://h:1/v1 (runs/a)", "replay of qwen via http://h:1/v1 (runs/a)"),
    ("replay:runs/a", None, None, "replay of runs/a"),
    (None, None, None, NOT_RECORDED),
    ("", None, None, NOT_RECORDED),
    ("scripted:thing", None, None, "scripted:thing"),
])
def test_describe_backend(spec, host, label, want):
    assert describe_backend(spec, host, label) == want


def test_hosts_lose_credentials_paths_and_control_characters():
    assert public_host("https://user:sk-secret@llm.example.org:8443/v1?key=x#f") == "llm.example.org:8443"
    assert public_host("alice@10.0.0.5:8000") == "10.0.0.5:8000"
    assert public_host(None) == ""
    text = describe_backend("openai:m\x1b[31m\u202e", "h\x07ost:1")
    assert text == "openai:m via host:1"


def test_secrets_in_stored_text_are_scrubbed_and_long_parts_clipped():
    key = "sk-" + "A1b2" * 12
    assert key not in describe_backend(f"openai:{key}")
    long = describe_backend("openai:" + "m" * 5000)
    assert len(long) < 300 and "more characters cut" in long


def test_agent_setup_reads_backend_profile_and_prompt_set():
    setup = agent_setup({"llm": "openai:qwen", "llm_host": "h:1", "profile": "careful",
                         "prompts": "/abs/path/my-prompts/"})
    assert setup == AgentSetup("openai:qwen via h:1", "careful", "my-prompts")
    assert setup.text() == "openai:qwen via h:1; profile careful; prompts my-prompts"
    assert agent_setup({"llm": "offline"}).text() == OFFLINE_LABEL
    assert agent_setup({}).text() == NOT_RECORDED
    assert prompt_set_name("prompts.yaml") == "prompts.yaml" and prompt_set_name("") == ""
