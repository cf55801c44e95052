"""Fuzz target: the codec's decoder, the SecOC verifier in front of a codec, and a node's receive path.

Every input (see tests/fuzz/corpus.py for its byte layout) goes through three receive paths:

* `codec`: `Codec.decode_frame` with a rolling-counter tracker;
* `secured`: `Verifier.check`, then a second codec, then `Verifier.commit` (the order a node uses
  with authentication on); inputs flagged "re-sign" get a valid trailer first, so mutated payloads
  also reach the decoder behind a MAC that verifies (an insider sending garbage);
* `node`: `VehicleNode._handle` of a node built as in tests/node_harness.py (with SecOC and the same
  keys once the node has it; re-signed inputs reach it re-signed too).

Invariants, checked on every input: no exception escapes; a rejected frame changes no state (the
counter tracker, the verifier's freshness table, the node's stream tables and pending requests are
compared before and after; the one documented exception is the counter tracker's resynchronisation
candidate, which a rejected counter jump sets); memory stays bounded (tracemalloc over the last fifth
of the run: what was allocated and is still alive stays below a bound; state grows only with new
streams, at most 254 sources x 7 messages per table).

    python -m tests.fuzz.fuzz_decoder --inputs N [--seed S] [--engine hypothesis|atheris] [--log LOG ...]

prints one JSON object (frames fuzzed, crashes, invariant violations, rejections by reason per path,
memory) and exits 1 if any invariant failed. Hypothesis is the default engine (deterministic for a
seed); atheris (coverage-guided) is used when asked for and installed (`pip install atheris`).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import gc
import json
import os
import sys
import time
import traceback
import tracemalloc
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import can

from firmware_py.can.codec import Codec
from firmware_py.can.counters import CounterTracker
from firmware_py.can.frame_bits import clear_caches as clear_frame_caches
from firmware_py.can.keys import sil_keyring
from firmware_py.can.rejection import Rejection, RejectReason
from firmware_py.can.secoc import Authenticator, SecOCError, Verifier
from firmware_py.clock import SimulatedClock
from firmware_py.config import NodeConfig
from firmware_py.node import V2X, VEHICLE, VehicleNode

from .corpus import FD, HEADER, MAX_DATA, RESIGN, SIL_KEY_SEED, from_input, seed_corpus

MEMORY_BOUND_BYTES = 256 << 10  # growth allowed over the last fifth of a run
NODE_ADDRESS = 0x21
STEP_S = 0.001  # simulated time per input: freshness moves on, as on a live bus
# What counts as the target's memory: allocations made in these files (not the engine's own bookkeeping).
_TRACED = ("*/firmware_py/*", "*/cantools/*", "*/site-packages/can/*", "*/cryptography/*")


class InvariantViolation(AssertionError):
    def __init__(self, path: str, reason: str, detail: str) -> None:
        super().__init__(f"{path}: frame rejected with {reason} changed state: {detail}")
        self.path, self.reason = path, reason


def _counters(tracker: CounterTracker | None) -> tuple[Any, ...]:
    assert tracker is not None
    return dict(tracker._last), dict(tracker._candidate), tracker.lost_frames


def _same_counters(before: tuple[Any, ...], after: tuple[Any, ...], reason: RejectReason) -> bool:
    if reason is RejectReason.COUNTER_JUMP:  # by design it remembers the jump as a resync candidate
        return before[0] == after[0] and before[2] == after[2]
    return before == after


class FuzzTarget:
    def __init__(self) -> None:
        self.clock = SimulatedClock(100.0)
        keys = sil_keyring(SIL_KEY_SEED)
        self.codec = Codec(counters=CounterTracker())
        self.secured_codec = Codec(counters=CounterTracker())
        self.authenticator = Authenticator(keys, self.clock)
        self.verifier = Verifier(keys, self.clock, max_invalids=None)  # a long run must not spend the key
        self._buses = [can.Bus(interface="virtual", channel=f"fuzz-{id(self)}-{i}") for i in range(2)]
        node_config: dict[str, Any] = {"address": NODE_ADDRESS}
        if "sil_key_seed" in {f.name for f in dataclasses.fields(NodeConfig)}:  # a node with SecOC: same keys
            node_config["sil_key_seed"] = SIL_KEY_SEED
        self.node = VehicleNode(NodeConfig(**node_config), self._buses[0], self._buses[1], self.clock)
        self.rejected: dict[str, collections.Counter[str]] = {p: collections.Counter() for p in ("codec", "secured", "node")}
        self.accepted: collections.Counter[str] = collections.Counter()
        self.resigned = 0
        self.inputs = 0

    def close(self) -> None:
        self.node.close()
        for bus in self._buses:
            bus.shutdown()

    # --- one input --------------------------------------------------------------------------------
    def run_one(self, raw: bytes) -> None:
        """Feed one input through the three paths; raises InvariantViolation or whatever escaped."""
        self.inputs += 1
        self.clock.advance(STEP_S)
        frame, resign, vehicle_bus = from_input(raw)
        self._codec_path(frame)
        signed = self._signed(frame) if resign else frame
        self._secured_path(signed)
        self._node_path(signed, VEHICLE if vehicle_bus else V2X)

    def _signed(self, frame: can.Message) -> can.Message:
        """A copy with a valid trailer (the same one for the verifier here and a node with SecOC)."""
        frame = can.Message(arbitration_id=frame.arbitration_id, is_extended_id=frame.is_extended_id,
                            is_fd=frame.is_fd, data=bytearray(frame.data))
        try:
            self.authenticator.protect(frame)
            self.resigned += 1
        except SecOCError:
            pass  # not a cooperation frame of the right length: it goes in as it is
        return frame

    def _codec_path(self, frame: can.Message) -> None:
        before = _counters(self.codec.counters)
        result = self.codec.decode_frame(frame)
        if isinstance(result, Rejection):
            self.rejected["codec"][result.reason.value] += 1
            if not _same_counters(before, _counters(self.codec.counters), result.reason):
                raise InvariantViolation("codec", result.reason.value, f"{result}; the counter tracker moved")
        else:
            self.accepted["codec"] += 1

    def _secured_path(self, frame: can.Message) -> None:
        before = (self.verifier.state(), _counters(self.secured_codec.counters))
        checked = self.verifier.check(frame)
        if isinstance(checked, Rejection):
            self.rejected["secured"][checked.reason.value] += 1
            if (self.verifier.state(), _counters(self.secured_codec.counters)) != before:
                raise InvariantViolation("secured", checked.reason.value, f"{checked}; verifier or codec moved")
            return
        result = self.secured_codec.decode_frame(frame)
        if isinstance(result, Rejection):
            self.rejected["secured"][result.reason.value] += 1
            if self.verifier.state() != before[0] or not _same_counters(
                    before[1], _counters(self.secured_codec.counters), result.reason):
                raise InvariantViolation("secured", result.reason.value, f"{result}; verifier or codec moved")
            return
        self.verifier.commit(checked)
        self.accepted["secured"] += 1

    def _node_state(self) -> tuple[Any, ...]:
        n = self.node
        tables = tuple(dict(t._entries) for t in (n.peers, n.peer_intents, n.peer_health, n.ego_state, n.ego_goal))
        verifier = getattr(n, "verifier", None)  # once the node authenticates
        return tables, tuple(n._requests), verifier.state() if verifier else None, _counters(n.codec.counters)

    def _node_path(self, frame: can.Message, bus_name: str) -> None:
        n = self.node
        before, rejected_before = self._node_state(), collections.Counter(n.rx_rejected)
        n._handle(bus_name, frame, self.clock.now())
        new = n.rx_rejected - rejected_before
        if not new:
            self.accepted["node"] += 1
            return
        (reason_value,) = new  # one frame, at most one rejection
        self.rejected["node"][reason_value] += 1
        after = self._node_state()
        if after[:3] != before[:3] or not _same_counters(before[3], after[3], RejectReason(reason_value)):
            raise InvariantViolation("node", reason_value, f"0x{frame.arbitration_id:X}, {len(frame.data)} bytes "
                                     f"on the {bus_name} bus; the node's tables or counters moved")

    def state_sizes(self) -> dict[str, int]:
        assert self.codec.counters and self.secured_codec.counters and self.node.codec.counters
        return {"codec_streams": len(self.codec.counters._last), "verifier_streams": len(self.verifier.state()),
                "secured_codec_streams": len(self.secured_codec.counters._last),
                "node_peers": len(self.node.peers), "node_streams": len(self.node.codec.counters._last)}


# --- the run: inputs from an engine, invariants counted --------------------------------------------
@dataclasses.dataclass
class FuzzRun:
    target: FuzzTarget
    total: int
    raise_on_failure: bool = False
    crashes: list[dict[str, str]] = dataclasses.field(default_factory=list)
    violations: list[dict[str, str]] = dataclasses.field(default_factory=list)
    trace_memory: bool = True
    memory_growth: int | None = None  # bytes allocated and still alive over the last fifth of the run
    memory_inputs: int = 0
    n_crashes: int = 0
    n_violations: int = 0
    violations_by_kind: collections.Counter[str] = dataclasses.field(default_factory=collections.Counter)

    def feed(self, raw: bytes) -> None:
        if self.trace_memory and self.target.inputs == self.total - self.total // 5:
            gc.collect()
            tracemalloc.start()  # tracing costs ~8x: only the last fifth, once the tables have filled
        try:
            self.target.run_one(raw)
        except InvariantViolation as exc:
            self.n_violations += 1
            self.violations_by_kind[f"{exc.path}/{exc.reason}"] += 1
            self._record(self.violations, raw, str(exc))
        except Exception as exc:  # noqa: BLE001 - the point of fuzzing: anything that escapes is a crash
            self.n_crashes += 1
            self._record(self.crashes, raw, "".join(traceback.format_exception_only(exc)).strip())
        if self.target.inputs == self.total and tracemalloc.is_tracing():
            clear_frame_caches()  # bounded by construction (tests/test_frame_bits.py); not state that grows
            gc.collect()
            snap = tracemalloc.take_snapshot().filter_traces(
                [tracemalloc.Filter(True, pattern) for pattern in _TRACED])
            tracemalloc.stop()
            self.memory_growth = sum(stat.size for stat in snap.statistics("filename"))
            self.memory_inputs = self.total // 5

    def _record(self, into: list[dict[str, str]], raw: bytes, what: str) -> None:
        if len(into) < 20:
            into.append({"input_hex": raw.hex(), "error": what})
        if self.raise_on_failure:
            raise AssertionError(f"{what} on input {raw.hex()}")

    def report(self, engine: str, elapsed_s: float, seeds: int) -> dict[str, Any]:
        t = self.target
        return {
            "engine": engine, "frames_fuzzed": t.inputs, "seed_corpus": seeds, "elapsed_s": round(elapsed_s, 2),
            "crashes": self.n_crashes, "invariant_violations": self.n_violations,
            "violations_by_path_and_reason": dict(sorted(self.violations_by_kind.items())),
            "rejected_by_reason": {path: dict(sorted(c.items())) for path, c in t.rejected.items()},
            "accepted": dict(t.accepted), "resigned": t.resigned,
            "memory": {"traced_inputs": self.memory_inputs, "growth_bytes": self.memory_growth,
                       "bound_bytes": MEMORY_BOUND_BYTES, "ok": self._memory_ok},
            "state_sizes": t.state_sizes(),
            "crash_examples": self.crashes, "violation_examples": self.violations,
        }

    @property
    def _memory_ok(self) -> bool | None:
        return None if self.memory_growth is None else self.memory_growth < MEMORY_BOUND_BYTES

    @property
    def ok(self) -> bool:
        return not self.n_crashes and not self.n_violations and self._memory_ok is not False


def hypothesis_engine(corpus: Sequence[bytes], n: int, feed: Callable[[bytes], None], seed: int | None) -> None:
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hypothesis_seed
    from hypothesis import strategies as st

    fd_lengths = (0, 8, 12, 16, 20, 24, 32, 48, 64)

    @st.composite
    def inputs(draw: Any) -> bytes:
        if draw(st.integers(0, 19)) == 0:  # now and then, bytes from nowhere
            return draw(st.binary(min_size=0, max_size=HEADER.size + MAX_DATA))
        raw = bytearray(draw(st.sampled_from(corpus)))
        for _ in range(draw(st.integers(0, 4))):
            op = draw(st.integers(0, 8))
            size = len(raw)
            if op == 0 and size:  # flip one bit anywhere (flags, ID, payload, trailer)
                bit = draw(st.integers(0, 8 * size - 1))
                raw[bit // 8] ^= 1 << (bit % 8)
            elif op == 1 and size:  # set one byte
                raw[draw(st.integers(0, size - 1))] = draw(st.integers(0, 255))
            elif op == 2:  # another length: truncate or extend the data
                new = draw(st.integers(0, MAX_DATA))
                data = raw[HEADER.size:]
                raw = raw[:HEADER.size] + (data[:new] if new <= len(data) else data + draw(
                    st.binary(min_size=new - len(data), max_size=new - len(data))))
            elif op == 3:  # a legal FD length, zero-padded
                new = draw(st.sampled_from(fd_lengths))
                raw = raw[:HEADER.size] + raw[HEADER.size:HEADER.size + new].ljust(new, b"\0")
            elif op == 4 and size >= HEADER.size:  # another source address
                raw[1] = draw(st.integers(0, 255))
            elif op == 5 and size >= HEADER.size:  # another destination, or another message type
                raw[draw(st.sampled_from((2, 3)))] = draw(st.integers(0, 255))
            elif op == 6 and size:  # flags: 11/29-bit, FD, re-sign, bus
                raw[0] ^= draw(st.sampled_from((1, 2, 4, 8)))
            elif op == 7:  # splice another seed's payload behind this ID
                other = draw(st.sampled_from(corpus))
                raw = raw[:HEADER.size] + bytearray(other[HEADER.size:])
            elif op == 8 and size:  # re-sign it: a valid MAC over whatever it now holds
                raw[0] |= RESIGN | FD
        return bytes(raw)

    @settings(max_examples=n, database=None, deadline=None, derandomize=seed is None,
              suppress_health_check=list(HealthCheck), phases=[Phase.generate])
    @given(inputs())
    def run(raw: bytes) -> None:
        feed(raw)

    if seed is not None:
        run = hypothesis_seed(seed)(run)
    run()


def atheris_engine(corpus_dir: Path, n: int, feed: Callable[[bytes], None], done: Callable[[], int]) -> None:
    import atheris

    count = 0

    def one(raw: bytes) -> None:
        nonlocal count
        feed(raw)
        count += 1
        if count >= n:
            os._exit(done())  # libFuzzer would exit without Python's own shutdown: report first

    with contextlib.redirect_stdout(sys.stderr):  # stdout carries the JSON report only
        atheris.instrument_all()  # coverage feedback from every loaded module (codec, cantools, verifier, node)
    atheris.Setup([sys.argv[0], f"-runs={n + 100}", f"-max_len={HEADER.size + MAX_DATA}", str(corpus_dir)], one)
    atheris.Fuzz()


def fuzz(n: int, *, engine: str = "hypothesis", seed: int | None = None, logs: Sequence[Path] = (),
         fleet_seeds: bool = True, raise_on_failure: bool = False, memory: bool = True) -> dict[str, Any]:
    corpus = seed_corpus(logs, fleet=fleet_seeds)
    target = FuzzTarget()
    run = FuzzRun(target, n, raise_on_failure, trace_memory=memory and n >= 10)
    t0 = time.perf_counter()
    try:
        if engine == "hypothesis":
            hypothesis_engine(corpus, n, run.feed, seed)
        elif engine == "atheris":
            import tempfile

            with tempfile.TemporaryDirectory() as tmp:
                for i, raw in enumerate(corpus):
                    (Path(tmp) / f"seed-{i:04d}").write_bytes(raw)

                def done() -> int:
                    print(json.dumps(run.report(engine, time.perf_counter() - t0, len(corpus)), indent=2), flush=True)
                    return 0 if run.ok else 1
                atheris_engine(Path(tmp), n, run.feed, done)
        else:
            raise ValueError(f"unknown engine {engine!r}: hypothesis or atheris")
    finally:
        if tracemalloc.is_tracing():
            tracemalloc.stop()
        target.close()
    report = run.report(engine, time.perf_counter() - t0, len(corpus))
    report["ok"] = run.ok
    return report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.fuzz.fuzz_decoder", description=__doc__.splitlines()[0])
    p.add_argument("--inputs", type=int, default=10_000, help="inputs to fuzz (default 10000)")
    p.add_argument("--seed", type=int, help="random seed (default: hypothesis' fixed derandomised run)")
    p.add_argument("--engine", choices=("hypothesis", "atheris"), default="hypothesis")
    p.add_argument("--log", type=Path, action="append", default=[], help="candump -L log to seed from (repeatable)")
    p.add_argument("--no-fleet-seeds", action="store_true", help="do not seed from a short lock-step fleet run")
    p.add_argument("--no-memory", action="store_true", help="skip the tracemalloc check (faster)")
    args = p.parse_args(argv)
    if args.inputs < 1:
        p.error("--inputs must be at least 1")
    report = fuzz(args.inputs, engine=args.engine, seed=args.seed, logs=args.log,
                  fleet_seeds=not args.no_fleet_seeds, memory=not args.no_memory)
    print(json.dumps(report, indent=2))
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
