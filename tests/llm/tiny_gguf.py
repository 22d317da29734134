"""A tiny llama-architecture GGUF model with random weights, for tests against a real llama.cpp server.

:func:`write_tiny_llama` writes a valid GGUF file (the ``gguf`` package's writer) that llama.cpp loads
and serves: 2 layers, hidden size 64, 4 heads, a SentencePiece-style (``"llama"``) vocabulary of a few
hundred tokens (more with a corpus) with all 256 byte tokens (so any text tokenizes) and a ChatML chat template (so
``/v1/chat/completions`` renders messages).  The weights come from a seeded ``numpy.random.Generator``:
the answers are junk, which is what a test of refusals, length errors and fallbacks wants.

Layout (numpy shapes; GGUF stores them reversed, which is llama.cpp's ``{ne0, ne1}``):
``token_embd.weight`` (n_vocab, n_embd), ``output_norm.weight`` (n_embd,), ``output.weight``
(n_vocab, n_embd), and per layer ``blk.i.attn_norm.weight`` (n_embd,), ``attn_q`` / ``attn_output``
(n_embd, n_embd), ``attn_k`` / ``attn_v`` (n_kv_head * head_dim, n_embd), ``ffn_norm.weight``
(n_embd,), ``ffn_gate`` / ``ffn_up`` (n_ff, n_embd), ``ffn_down`` (n_embd, n_ff); all float32.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: ChatML, rendered by llama-cpp-python's Jinja2 chat formatter from the model's metadata.
CHAT_TEMPLATE = (
    "{% for message in messages %}"
    "{{ '<|im_start|>' + message['role'] + '\n' + message['content'] + '<|im_end|>' + '\n' }}"
    "{% endfor %}"
    "{% if add_generation_prompt %}{{ '<|im_start|>assistant\n' }}{% endif %}"
)

_SPECIAL = ("<unk>", "<s>", "</s>", "<|im_start|>", "<|im_end|>")
_WORDS = (
    "the", "a", "of", "to", "and", "is", "in", "it", "for", "on", "with", "as", "that", "this", "be", "are",
    "or", "not", "each", "one", "from", "by", "an", "at", "body", "bodies", "skill", "leaf", "design",
    "voxel", "robot", "fitness", "walker", "reasoning", "true", "false", "null", "ok", "add", "no_add",
    "propose", "json", "reply", "object", "nothing", "else",
)  # fmt: skip
_PIECES = ('{"', '":', '",', '"}', "},", "[[", "]]", "],", "0,", "1,", "2,", "3,", "4,", "\\n")
#: Words of a corpus given to :func:`vocabulary` that become pieces (the most frequent first).
MAX_CORPUS_WORDS = 400


def _corpus_words(corpus: str) -> list[str]:
    counts: dict[str, int] = {}
    for word in re.findall(r"[A-Za-z_]{2,}", corpus):
        counts[word] = counts.get(word, 0) + 1
    ranked = sorted((w for w, n in counts.items() if n >= 2), key=lambda w: (-counts[w], w))
    return ranked[:MAX_CORPUS_WORDS]


@dataclass(frozen=True)
class TinyModel:
    """What :func:`write_tiny_llama` wrote."""

    path: Path
    """The GGUF file."""
    n_vocab: int
    """Tokens in the vocabulary (control, byte and text pieces)."""
    context_length: int
    """The training context the metadata states (``llama.context_length``)."""


def vocabulary(corpus: str = "") -> tuple[list[str], list[float], list[int]]:
    """``(tokens, scores, token types)``: control tokens, the 256 byte tokens ``<0xXX>``, then text pieces
    (``▁`` marks a leading space, as SentencePiece writes it): every printable ASCII character, a few
    JSON pieces, and every prefix of a built-in word list plus the frequent words of ``corpus``, with and
    without ``▁`` (prefixes, so that SentencePiece's pairwise merges reach whole words).  Scores prefer
    longer pieces.  Text the pieces do not cover falls back to byte tokens."""
    from gguf import TokenType

    tokens: list[str] = list(_SPECIAL)
    types: list[int] = [int(TokenType.UNKNOWN)] + [int(TokenType.CONTROL)] * (len(_SPECIAL) - 1)
    tokens += [f"<0x{b:02X}>" for b in range(256)]
    types += [int(TokenType.BYTE)] * 256
    pieces = ["▁"] + [chr(c) for c in range(33, 127)] + ["▁" + chr(c) for c in range(33, 127)] + list(_PIECES)
    for word in (*_WORDS, *_corpus_words(corpus)):
        for k in range(2, len(word) + 1):
            pieces += [word[:k], "▁" + word[:k]]
    seen: set[str] = set(tokens)
    for p in pieces:
        if p not in seen:
            seen.add(p)
            tokens.append(p)
            types.append(int(TokenType.NORMAL))
    n_fixed = len(_SPECIAL) + 256
    scores = [0.0] * n_fixed + [float(len(t)) for t in tokens[n_fixed:]]
    return tokens, scores, types


def write_tiny_llama(path: str | Path, *, seed: int = 0, n_layer: int = 2, n_embd: int = 64, n_head: int = 4,
                     n_kv_head: int = 2, n_ff: int = 128, context_length: int = 8192,
                     name: str = "tiny-llama", corpus: str = "") -> TinyModel:
    """Write the model to ``path`` (a ``.gguf`` file) and return what was written.

    ``seed`` seeds the ``numpy.random.Generator`` of the weights (normal, std 0.02; norms are ones), so
    the same arguments give the same bytes.  ``corpus`` adds its frequent words to the vocabulary
    (:func:`vocabulary`), so that text like it takes about as many tokens as with a real tokenizer.
    ``n_embd`` must divide by ``n_head`` and ``n_head`` by ``n_kv_head`` (grouped-query attention).
    """
    import gguf

    if n_embd % n_head or n_head % n_kv_head:
        raise ValueError(f"n_embd {n_embd} must divide by n_head {n_head}, and n_head by n_kv_head {n_kv_head}")
    path = Path(path)
    rng = np.random.default_rng(seed)
    tokens, scores, types = vocabulary(corpus)
    n_vocab = len(tokens)
    head_dim = n_embd // n_head

    w = gguf.GGUFWriter(str(path), "llama")
    w.add_name(name)
    w.add_context_length(context_length)
    w.add_embedding_length(n_embd)
    w.add_block_count(n_layer)
    w.add_feed_forward_length(n_ff)
    w.add_head_count(n_head)
    w.add_head_count_kv(n_kv_head)
    w.add_rope_dimension_count(head_dim)
    w.add_layer_norm_rms_eps(1e-5)
    w.add_vocab_size(n_vocab)
    w.add_file_type(int(gguf.LlamaFileType.ALL_F32))
    w.add_tokenizer_model("llama")
    w.add_token_list(tokens)
    w.add_token_scores(scores)
    w.add_token_types(types)
    w.add_bos_token_id(1)
    w.add_eos_token_id(2)
    w.add_unk_token_id(0)
    w.add_add_bos_token(True)
    w.add_add_eos_token(False)
    w.add_chat_template(CHAT_TEMPLATE)

    def normal(*shape: int) -> np.ndarray:
        return (rng.standard_normal(shape) * 0.02).astype(np.float32)

    ones = np.ones(n_embd, dtype=np.float32)
    w.add_tensor("token_embd.weight", normal(n_vocab, n_embd))
    for i in range(n_layer):
        w.add_tensor(f"blk.{i}.attn_norm.weight", ones)
        w.add_tensor(f"blk.{i}.attn_q.weight", normal(n_embd, n_embd))
        w.add_tensor(f"blk.{i}.attn_k.weight", normal(n_kv_head * head_dim, n_embd))
        w.add_tensor(f"blk.{i}.attn_v.weight", normal(n_kv_head * head_dim, n_embd))
        w.add_tensor(f"blk.{i}.attn_output.weight", normal(n_embd, n_embd))
        w.add_tensor(f"blk.{i}.ffn_norm.weight", ones)
        w.add_tensor(f"blk.{i}.ffn_gate.weight", normal(n_ff, n_embd))
        w.add_tensor(f"blk.{i}.ffn_up.weight", normal(n_ff, n_embd))
        w.add_tensor(f"blk.{i}.ffn_down.weight", normal(n_embd, n_ff))
    w.add_tensor("output_norm.weight", ones)
    w.add_tensor("output.weight", normal(n_vocab, n_embd))

    w.write_header_to_file()
    w.write_kv_data_to_file()
    w.write_tensors_to_file()
    w.close()
    return TinyModel(path, n_vocab, context_length)
