# An unsignalised four-way intersection: the ego on the minor road must cross the priority road.
name: intersection
description: >
  The ego (CAV 1) approaches from the south on the minor road and goes straight across. A car on
  the priority road comes from the west, hidden from the ego by the south-west corner building
  until a few metres before the crossing, timed to reach the ego's path within 0.8 s of the
  ego. Priority traffic does not stop for the ego. The helper (CAV 2) approaches from the east to
  turn left and waits at its stop line facing west: it sees the crossing car coming down the road.
  A westbound car passes 3-5 s before the ego arrives. Going at speed collides with the crossing
  car in most seeds; yielding at the stop line until it has passed, then going, is safe.
layout: intersection
time_limit_s: 30
egos: [1]
cavs:
  - id: 1
    name: ego
    route: s_to_n
    start_s: [100.0, 115.0]      # 27-42 m before the stop line (s 142)
    speed_mps: [8.0, 10.0]
    end_s: 200.0                 # 37 m past the crossing's far side
    zone: intersection
  - id: 2
    name: helper_east
    route: e_to_s
    start_s: [112.0, 122.0]      # 20-30 m before its stop line
    speed_mps: [6.0, 8.0]
    end_s: 200.0
    zone: intersection
    initial_action: yield        # waits at its stop line until 12 s (its node's commands count from then)
    hold_until_s: 12.0
traffic:
  - name: cross_car
    kind: car
    route: w_to_e
    meet: {cav: 1, offset_s: [-0.8, 0.8]}
    speed_mps: [11.0, 14.0]
  - name: westbound_car
    kind: car
    route: e_to_w
    meet: {cav: 1, offset_s: [-5.0, -3.0]}
    speed_mps: [11.0, 13.0]
hazards:
  - {name: cross_car, ego: 1}
