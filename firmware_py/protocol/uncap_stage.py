"""The UNCAP cooperation stage for the node: BARE peers -> SPARE selection -> requests, answers
with object reports (groupcast), and the collection of answers to our own requests.

Requests are repeated every `request_period_cycles` while a peer stays selected, so the ego keeps
a fresh view; an answer is taken if it arrives within `max_request_age_cycles` of the request (a
request sent in cycle k is answered in k+1 and received in k+2 on a lock-step bus).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from firmware_py.can.messages import ObjectReport, SpareRequest
from firmware_py.perception.objects import PerceivedObject
from firmware_py.protocol.requests import ReportCollector, RequestConfig, build_request, plan_answers
from firmware_py.protocol.spare import select_peers
from firmware_py.stages import CycleInputs

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CooperationConfig:
    d_m: float = 50.0
    require_ego_heading: bool = False  # the public code's extra condition; off as in the paper
    # 60 m back: at a merge the traffic that matters closes from behind (2-4 s at 15-30 m/s closing)
    request: RequestConfig = RequestConfig(half_width_m=15.0, extend_back_m=60.0, extend_ahead_m=40.0)
    request_period_cycles: int = 1
    answer_frame_budget: int = 8  # OBJECT_REPORT frames per cycle for all requesters together
    max_request_age_cycles: int = 3
    # helpers' objects stay in the scene this long after they were observed, predicted to the
    # present (ReportCollector): 5 periods ride out a lost answer or a short burst, well inside
    # the 10 periods after which peer data must be gone
    report_hold_s: float = 0.5
    select_all: bool = False  # ask every valid peer (the no_spare baseline), not Algorithm 1's choice


@dataclass
class UncapCooperation:
    address: int
    config: CooperationConfig = field(default_factory=CooperationConfig)

    def __post_init__(self) -> None:
        self.collector = ReportCollector(self.address, self.config.max_request_age_cycles, self.config.report_hold_s)
        self._seq = 0
        self.selected: list[int] = []
        self.selections = 0
        self.requests_sent = 0
        self.objects_answered = 0
        self.objects_cut = 0
        self._no_goal_logged = False

    def requests(self, inputs: CycleInputs, own: Sequence[Any] = ()) -> Sequence[SpareRequest]:
        if inputs.goal is None:
            if not self._no_goal_logged:
                log.info("node %d: no EGO_GOAL yet; SPARE selects nobody until one arrives", self.address)
                self._no_goal_logged = True
            self.selected = []
            return ()
        ego_xy = (inputs.ego.x_m, inputs.ego.y_m)
        self.selected = (sorted(inputs.peers) if self.config.select_all else
                         select_peers(ego_xy, inputs.goal.goal_xy_m, inputs.peers, self.config.d_m,
                                      self.config.require_ego_heading))
        self.selections += bool(self.selected)
        if not self.selected or inputs.cycle % self.config.request_period_cycles:
            return ()
        self._seq = (self._seq + 1) % 256
        out = [build_request(self.address, peer, ego_xy, inputs.goal.goal_xy_m, self._seq, self.config.request)
               for peer in self.selected]
        for request in out:
            self.collector.note_request(request, inputs.cycle)
        self.requests_sent += len(out)
        return out

    def answers(self, inputs: CycleInputs, requests: Sequence[SpareRequest], own: Sequence[Any]) -> Sequence[ObjectReport]:
        objects = [o for o in own if isinstance(o, PerceivedObject)]
        plan = plan_answers(requests, objects, inputs.t_s, inputs.cycle % 256, self.address,
                            self.config.answer_frame_budget)
        self.objects_answered += sum(len(r.objects) for r in plan.reports)
        self.objects_cut += len(plan.cut)
        return plan.reports

    def received(self, t_s: float, cycle: int, message: Any) -> None:
        if isinstance(message, ObjectReport):
            self.collector.offer(message, cycle, t_s)

    def collected(self, inputs: CycleInputs) -> Mapping[int, Sequence[PerceivedObject]]:
        return self.collector.take(inputs.t_s)

    def metrics(self) -> dict[str, Any]:
        return {"selected_now": self.selected, "cycles_with_selection": self.selections,
                "requests_sent": self.requests_sent, "objects_answered": self.objects_answered,
                "objects_cut_by_budget": self.objects_cut, "collector": dataclasses.asdict(self.collector.stats)}
