"""Which receive verdicts of a real-time run belong to an attacker's frames.

Lock-step tags each attack frame object and follows it to every receiver (hil_sim/sil/
fault_wiring.py). Between processes there is no shared frame object, so a frame is known by its
content (ID and bytes: node_faults.frame_digest) and time: each attacker process notes every frame
it sent with the monotonic time just before the send, each node the frames it received from the
sources an attacker imitates, with its verdict and the time of its receive task (one monotonic
clock for every process on a host). A reception is an attack delivery if it has the digest of a
frame the attacker sent and came after that send; each send matches at most one reception per
node, the earliest. A replayed frame's genuine original (received about `delay_s` before the
replay was sent) is therefore never counted as the replay. Ambiguous only where the same bytes
are sent again by someone else after the attacker (a replay delay shorter than the bus latency;
a dup fault's copy, which is then counted in its place).
"""

from __future__ import annotations

import bisect
import collections
from typing import Any


def match(sent: list[list[Any]], received: list[list[Any]]) -> collections.Counter[str]:
    """Verdicts of the receptions that are deliveries of `sent` ([digest, t]) among `received`
    ([digest, t, verdict]) at one node."""
    sends: dict[str, list[float]] = collections.defaultdict(list)
    for digest, t in sent:
        sends[digest].append(t)
    rx: dict[str, list[tuple[float, str]]] = collections.defaultdict(list)
    for digest, t, verdict in received:
        if digest in sends:
            rx[digest].append((t, verdict))
    out: collections.Counter[str] = collections.Counter()
    for digest, times in sends.items():
        got = sorted(rx.get(digest, ()))
        j = 0
        for a in sorted(times):
            j = bisect.bisect_left(got, (a, ""), lo=j)
            if j >= len(got):
                break
            out[got[j][1]] += 1
            j += 1
    return out


def attacker_verdicts(sent: list[list[Any]], traces: dict[int, list[list[Any]]]) -> dict[str, Any]:
    """lock-step's per-attacker figures (FaultWiring.report) from the sends and every node's trace."""
    total: collections.Counter[str] = collections.Counter()
    by_receiver: dict[str, dict[str, int]] = {}
    for address, rows in sorted(traces.items()):
        verdicts = match(sent, rows)
        total.update(verdicts)
        by_receiver[str(address)] = dict(sorted(verdicts.items()))
    delivered = sum(total.values())
    return {"delivered_to_nodes": delivered, "accepted_by_nodes": total["accepted"],
            "rejected_by_reason": {k: v for k, v in sorted(total.items()) if k != "accepted"},
            "fraction_rejected": (1.0 - total["accepted"] / delivered) if delivered else None,
            "by_receiver": by_receiver}
