# An urban street: a pedestrian steps out from in front of a parked truck into the ego's lane.
name: occluded_urban
description: >
  The ego (CAV 1) drives east along an urban street past a row of parked vehicles. A pedestrian
  stands on the south sidewalk just in front of a parked truck (x 0, 10 m long), hidden from the
  ego by it, and crosses the street, timed to reach the middle of the ego's lane from 1 s before
  to 1.5 s after the ego. The helper (CAV 2) creeps along the oncoming lane east of the truck at 1 m/s,
  waiting at the crossing, and sees the pedestrian. Keeping speed hits the pedestrian in most seeds; stopping
  short of the crossing until the pedestrian has crossed is safe.
layout: urban_street
time_limit_s: 25
egos: [1]
cavs:
  - id: 1
    name: ego
    route: east
    start_s: [88.0, 100.0]       # x -62 .. -50 (the truck spans x -5 .. 5)
    speed_mps: [9.0, 11.0]
    end_s: 215.0                 # x 65
    zone: urban
  - id: 2
    name: helper_oncoming
    route: west
    start_s: [115.0, 125.0]      # x 35 .. 25, facing west
    # creeps towards the crossing at walking pace, waiting for the pedestrian, until the ego is
    # past (its node's commands count from 12 s). Not standing: SPARE (paper eq. 3) never selects
    # a peer with speed 0, and at 1 m/s for 12 s it stays 10 m short of her crossing point.
    speed_mps: 1.0
    hold_until_s: 12.0
    end_s: 290.0
    zone: urban
parked:
  - {name: parked_truck, kind: truck, x_m: 0.0, y_m: -4.75}
  - {name: parked_car_w, kind: car, x_m: -16.0, y_m: -4.75}
  - {name: parked_car_e, kind: car, x_m: 22.0, y_m: -4.75}
  - {name: parked_car_n, kind: car, x_m: -30.0, y_m: 4.75, yaw_rad: 3.141592653589793}
walkers:
  - name: pedestrian
    kind: pedestrian
    path: [[[6.6, 7.4], -6.6], [[6.6, 7.4], 6.6]]   # from the south sidewalk across to the north one
    speed_mps: [1.2, 1.8]
    meet: {cav: 1, offset_s: [-1.0, 1.5]}
hazards:
  - {name: pedestrian, ego: 1}
