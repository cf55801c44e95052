"""The local language model: loading a GGUF with llama.cpp and scoring continuations.

llama.cpp is driven through llama-cpp-python's low-level API rather than ``Llama``: ``Llama``
gives no way to turn off llama.cpp's extra weight buffers, and its AMX kernels die with SIGSEGV on
these CPUs (AMX reported present, tile state not usable); ``Llama.save_state`` also copies the
logits of every evaluated position (262k floats each for Gemma). Here one sequence is kept in the
KV cache with the tokens that produced it; a prompt is scored by removing the cache past the
longest common prefix and evaluating the rest, and only the rows whose logits are needed (the
last prompt position, and the positions inside a multi-token continuation) are computed.
Model files: `model_files` (re-exported here).
"""

from __future__ import annotations

import ctypes
import logging
import math
import os
import sys
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_py.planning.model_files import (
    DEFAULT_CACHE_DIR,
    GEMMA3_270M,
    KNOWN_MODELS,
    SMOLLM2_135M,
    ModelUnavailable,
    gemma3_270m_path,
    resolve_model,
    smollm2_135m_path,
)

__all__ = ["DEFAULT_CACHE_DIR", "GEMMA3_270M", "KNOWN_MODELS", "SMOLLM2_135M", "ContinuationScorer", "Continuations",
           "GgufModel", "ModelUnavailable", "common_prefix", "gemma3_270m_path", "resolve_model", "smollm2_135m_path"]

log = logging.getLogger(__name__)
_llama_log = logging.getLogger(__name__ + ".llama_cpp")

_backend_ready = False


# Warnings llama.cpp prints on every load of these models that need no action: the full SWA
# cache is asked for on purpose, and Gemma's '</s>' token type is fixed up by llama.cpp itself.
_EXPECTED_WARNINGS = ("llama_kv_cache_iswa: using full-size SWA cache", "load: control-looking token")


def _forward_llama_log(level: int, text: bytes, _user: object) -> None:
    # ggml_log_level: 1 debug, 2 info, 3 warn, 4 error, 5 continuation; loading chatter is info.
    message = text.decode("utf-8", "replace").rstrip()
    severity = {3: logging.WARNING, 4: logging.ERROR}.get(level, logging.DEBUG)
    if severity == logging.WARNING and message.startswith(_EXPECTED_WARNINGS):
        severity = logging.INFO
    _llama_log.log(severity, "%s", message)


def _init_backend(passive_wait: bool) -> None:
    global _backend_ready, _log_callback
    if _backend_ready:
        return
    if passive_wait:
        if "llama_cpp" in sys.modules and os.environ.get("OMP_WAIT_POLICY", "").upper() != "PASSIVE":
            log.warning("llama_cpp was imported before the planner set OMP_WAIT_POLICY=PASSIVE; "
                        "OpenMP threads will spin (slow when the cores are shared)")
        # libgomp reads it once, when llama.cpp's libraries load: busy-waiting threads on shared
        # cores made a 230-token prompt 2-4x slower and one-token steps 8-10x slower here.
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import llama_cpp as lc
    _log_callback = lc.llama_log_callback(_forward_llama_log)  # kept alive: llama.cpp holds the pointer
    lc.llama_log_set(_log_callback, ctypes.c_void_p(0))
    lc.llama_backend_init()
    _backend_ready = True


_log_callback = None


@dataclass(frozen=True, slots=True)
class ModelInfo:
    path: str
    n_vocab: int
    n_ctx: int
    n_threads: int
    description: str


class GgufModel:
    """One model and one context holding one evaluated token sequence (the KV cache).

    Not thread-safe; one per process (the model worker) or per test.
    """

    def __init__(self, path: Path | str, *, n_ctx: int = 1536, n_threads: int = 2, n_batch: int = 256,
                 use_extra_buffers: bool = False, passive_wait: bool = True) -> None:
        path = Path(path)
        if not path.is_file():
            raise ModelUnavailable(f"planner model file not found: {path}")
        _init_backend(passive_wait)
        import llama_cpp as lc
        self._lc = lc
        mp = lc.llama_model_default_params()
        mp.use_extra_bufts = use_extra_buffers
        self._model = lc.llama_model_load_from_file(str(path).encode(), mp)
        if not self._model:
            raise ModelUnavailable(f"llama.cpp could not load {path} (not a GGUF it supports?)")
        cp = lc.llama_context_default_params()
        cp.n_ctx, cp.n_batch, cp.n_ubatch = n_ctx, n_batch, n_batch
        cp.n_threads = cp.n_threads_batch = n_threads
        cp.swa_full = True  # sliding-window layers keep every position, so a prefix can be cut anywhere
        cp.no_perf = True
        self._ctx = lc.llama_init_from_model(self._model, cp)
        if not self._ctx:
            lc.llama_model_free(self._model)
            raise ModelUnavailable(f"llama.cpp could not make a context for {path} (n_ctx {n_ctx})")
        self._batch = lc.llama_batch_init(n_batch, 0, 1)
        self._rows: dict[int, int] = {}  # cache position -> output row of the last decode
        self._finalizer = weakref.finalize(self, _free, lc, self._ctx, self._model, self._batch)
        self._vocab = lc.llama_model_get_vocab(self._model)
        self._mem = lc.llama_get_memory(self._ctx)
        self.n_vocab = int(lc.llama_vocab_n_tokens(self._vocab))
        self.n_ctx = int(lc.llama_n_ctx(self._ctx))  # llama.cpp may round it up
        # ... and clamps the batch to the context: a larger decode would abort the process.
        self.n_batch = min(n_batch, int(lc.llama_n_batch(self._ctx)), int(lc.llama_n_ubatch(self._ctx)))
        self.tokens: list[int] = []  # what the KV cache holds, position by position
        self.evaluated_tokens = 0  # total tokens decoded, for cost accounting
        buf = ctypes.create_string_buffer(256)
        lc.llama_model_desc(self._model, buf, len(buf))
        self.info = ModelInfo(str(path), self.n_vocab, self.n_ctx, n_threads, buf.value.decode(errors="replace"))

    def close(self) -> None:
        self._finalizer()

    # -- text --------------------------------------------------------------------------------
    def tokenize(self, text: str, *, bos: bool) -> list[int]:
        """Tokens of `text`; `bos` adds the model's start token if its vocabulary wants one."""
        raw = text.encode("utf-8")
        n_max = len(raw) + 8
        arr = (self._lc.llama_token * n_max)()
        n = self._lc.llama_tokenize(self._vocab, raw, len(raw), arr, n_max, bos, False)
        if n < 0:
            raise RuntimeError(f"tokenizer needs {-n} slots for {len(raw)} bytes")
        return list(arr[:n])

    def piece(self, token: int) -> bytes:
        buf = ctypes.create_string_buffer(64)
        n = self._lc.llama_token_to_piece(self._vocab, token, buf, len(buf), 0, False)
        return buf.raw[:max(n, 0)]

    def is_end(self, token: int) -> bool:
        return bool(self._lc.llama_vocab_is_eog(self._vocab, token))

    # -- evaluation --------------------------------------------------------------------------
    def truncate(self, n_keep: int) -> None:
        """Forget the cache past the first `n_keep` tokens."""
        n_keep = max(0, min(n_keep, len(self.tokens)))
        if n_keep == len(self.tokens):
            return
        if not self._lc.llama_memory_seq_rm(self._mem, 0, n_keep, -1):
            self._lc.llama_memory_clear(self._mem, True)
            n_keep = 0
        del self.tokens[n_keep:]
        self._rows = {pos: row for pos, row in self._rows.items() if pos < n_keep}

    def feed(self, tokens: Sequence[int], outputs: Sequence[int] = (-1,)) -> None:
        """Evaluate `tokens` after what the cache holds.

        `outputs`: indices into `tokens` (negative from the end) whose logits to compute, at most
        `n_batch` from the end; read them with `logprobs`. One decode computes several rows for
        little more than one, because the weights are streamed once.
        """
        if not tokens:
            raise ValueError("nothing to evaluate")
        n, base = len(tokens), len(self.tokens)
        if base + n > self.n_ctx:
            raise ValueError(f"prompt of {base + n} tokens exceeds n_ctx {self.n_ctx}")
        want = sorted({i % n for i in outputs})
        # Chunks of n_batch, the last one ending at the end, so every requested row lies in it.
        last_start = max(0, n - self.n_batch)
        if want and want[0] < last_start:
            raise ValueError(f"output rows must lie within the last {self.n_batch} tokens")
        starts = list(range(0, last_start, self.n_batch)) + [last_start]
        bounds = [(a, b) for a, b in zip(starts, starts[1:] + [n], strict=True) if b > a]
        self._rows = {}
        for a, b in bounds:
            batch = self._batch
            batch.n_tokens = b - a
            for k in range(a, b):
                j = k - a
                batch.token[j] = tokens[k]
                batch.pos[j] = base + k
                batch.n_seq_id[j] = 1
                batch.seq_id[j][0] = 0
                batch.logits[j] = k in want
            rc = self._lc.llama_decode(self._ctx, batch)
            if rc != 0:
                self.truncate(0)
                raise RuntimeError(f"llama_decode returned {rc}")
            self.tokens.extend(tokens[a:b])
            self.evaluated_tokens += b - a
        self._rows = {base + k: k - last_start for k in want}

    def save_sequence(self) -> bytes:
        """The KV state of the cached sequence (llama_state_seq_get_data), to restore later."""
        size = self._lc.llama_state_seq_get_size(self._ctx, 0)
        buf = (ctypes.c_uint8 * size)()
        n = self._lc.llama_state_seq_get_data(self._ctx, buf, size, 0)
        return bytes(buf[:n])

    def load_sequence(self, state: bytes, tokens: Sequence[int]) -> None:
        """Restore a state from `save_sequence`, taken when the cache held `tokens`."""
        self._lc.llama_memory_clear(self._mem, True)
        buf = (ctypes.c_uint8 * len(state)).from_buffer_copy(state)
        if self._lc.llama_state_seq_set_data(self._ctx, buf, len(state), 0) == 0:
            self.tokens = []
            raise RuntimeError("llama_state_seq_set_data refused the state")
        self.tokens = list(tokens)
        self._rows = {}

    def logits_at(self, position: int) -> np.ndarray:
        """Logits computed for cache `position` by the last `feed` (a view: copy to keep)."""
        if position not in self._rows:
            raise KeyError(f"no logits for position {position}; feed it with outputs=")
        ptr = self._lc.llama_get_logits_ith(self._ctx, self._rows[position])
        return np.ctypeslib.as_array(ptr, shape=(self.n_vocab,))

    def logprobs(self, position: int, token_ids: Sequence[int]) -> list[float]:
        """log softmax at `position`, at `token_ids` (one pass over the vocabulary)."""
        logits = self.logits_at(position)
        top = float(logits.max())
        lse = top + math.log(float(np.exp(logits - top, dtype=np.float64).sum()))
        return [float(logits[t]) - lse for t in token_ids]

    def argmax_at(self, position: int) -> int:
        return int(self.logits_at(position).argmax())


def _free(lc: object, ctx: object, model: object, batch: object) -> None:
    lc.llama_batch_free(batch)  # type: ignore[attr-defined]
    lc.llama_free(ctx)  # type: ignore[attr-defined]
    lc.llama_model_free(model)  # type: ignore[attr-defined]


def common_prefix(a: Sequence[int], b: Sequence[int]) -> int:
    n = min(len(a), len(b))
    i = 0
    while i < n and a[i] == b[i]:
        i += 1
    return i


@dataclass(frozen=True, slots=True)
class Continuations:
    """Log-probabilities of whole continuations after one prompt, and what they cost."""

    logprobs: tuple[float, ...]  # sum of token log-probabilities, one per continuation
    prompt_tokens: int
    evaluated_tokens: int  # tokens decoded for this prompt (prompt suffix + continuation tokens)


class ContinuationScorer:
    """Scores continuations of (prefix, suffix) prompts, reusing the evaluated prefix.

    The prefix (instructions, examples) is evaluated once and kept; a prompt's suffix reuses what
    it shares with the previous prompt of the same decision. `new_decision()` cuts the cache back
    to the prefix, so a decision's scores never depend on earlier decisions: llama.cpp's numbers
    differ slightly with how a sequence was split into batches (up to about 0.6 in a logit here).
    A multi-token continuation is scored one token at a time off the prompt, then cut away.
    """

    def __init__(self, model: GgufModel) -> None:
        self.model = model
        self._prefix_text: str | None = None
        self._prefix: list[int] = []
        self._fresh_decision = True
        self._token_cache: dict[str, list[int]] = {}

    def new_decision(self) -> None:
        self._fresh_decision = True

    def _continuation_tokens(self, text: str) -> list[int]:
        toks = self._token_cache.get(text)
        if toks is None:
            toks = self._token_cache[text] = self.model.tokenize(text, bos=False)
            if not toks:
                raise ValueError(f"continuation {text!r} has no tokens")
        return toks

    def prepare(self, prefix: str) -> list[int]:
        """Make the cache start with `prefix` evaluated on its own; returns its tokens."""
        m = self.model
        if prefix != self._prefix_text:
            self._prefix_text, self._prefix = prefix, m.tokenize(prefix, bos=True)
        n = len(self._prefix)
        if m.tokens[:n] != self._prefix:
            m.truncate(0)
            m.feed(self._prefix)
        return self._prefix

    def score(self, prefix: str, suffix: str, continuations: Sequence[str]) -> Continuations:
        m = self.model
        before = m.evaluated_tokens
        pre = self.prepare(prefix)
        target = pre + m.tokenize(suffix, bos=False)
        conts = [self._continuation_tokens(c) for c in continuations]
        if len(target) + max(len(c) for c in conts) > m.n_ctx:
            raise ValueError(f"prompt of {len(target)} tokens does not fit n_ctx {m.n_ctx}")
        keep = len(pre) if self._fresh_decision else max(len(pre), common_prefix(m.tokens, target))
        keep = min(keep, len(target) - 1)  # the last prompt token is always evaluated: its logits
        self._fresh_decision = False
        m.truncate(keep)
        # The longest continuation rides along in the prompt's batch, its rows computed there.
        lead = max(conts, key=len)
        rest = target[keep:] + lead[:-1]
        m.feed(rest, outputs=range(len(rest) - len(lead), len(rest)))
        end = len(target) - 1  # position of the last prompt token
        firsts = sorted({c[0] for c in conts})
        first_lp = dict(zip(firsts, m.logprobs(end, firsts), strict=True))
        lead_tail = sum(m.logprobs(end + i, [lead[i]])[0] for i in range(1, len(lead)))
        out = []
        for toks in conts:
            total = first_lp[toks[0]]
            if toks is lead:
                total += lead_tail
            else:
                for i in range(1, len(toks)):
                    m.truncate(len(target) + i - 1)
                    m.feed([toks[i - 1]])
                    total += m.logprobs(end + i, [toks[i]])[0]
            out.append(total)
        m.truncate(len(target))
        return Continuations(tuple(out), len(target), m.evaluated_tokens - before)

    def generate_line(self, text: str, max_tokens: int) -> str:
        """Greedy text after the last scored prompt plus `text`, up to a newline (the optional reason).

        Newlines before the first word are skipped (they would end an empty line)."""
        m = self.model
        m.feed(m.tokenize(text, bos=False))
        out = b""
        for _ in range(max_tokens):
            tok = m.argmax_at(len(m.tokens) - 1)
            if m.is_end(tok):
                break
            piece = m.piece(tok)
            if b"\n" in piece and out.strip():
                out += piece.split(b"\n", 1)[0]
                break
            out += piece.replace(b"\n", b" ")
            m.feed([tok])
        return out.decode("utf-8", "replace").strip()
