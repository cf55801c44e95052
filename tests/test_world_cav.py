"""CAV low-level control: the kinematic bicycle, path following, and how each command is read."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.can.messages import Action, LaneChange, VehicleCommand, Zone
from firmware_py.planning.braking import BrakingModel
from hil_sim.world.cav import CavSpec, ControlLimits, bicycle
from hil_sim.world.layouts import build_layout
from hil_sim.world.types import Command
from hil_sim.world.world import World

HIGHWAY = build_layout("highway_merge", upstream_m=100.0, downstream_m=2000.0)


def one_cav(layout, route, s0, v0, zone=Zone.NONE, **kw):
    return World(layout, [CavSpec(1, "ego", route, s0, v0, zone=zone)], [], [], [], time_limit_s=200.0, **kw)


def drive(world, cmd, seconds, dt=0.1):
    out = []
    for _ in range(round(seconds / dt)):
        world.apply_command(1, cmd)
        world.step(dt)
        out.append(world.ego_state(1))
    return out


def test_bicycle_goes_straight_with_zero_steering():
    x, y, yaw, v = (np.array([q]) for q in (0.0, 0.0, 0.3, 10.0))
    for _ in range(100):
        x, y, yaw, v = bicycle(x, y, yaw, v, np.zeros(1), np.zeros(1), np.array([2.8]), 0.1)
    assert yaw[0] == pytest.approx(0.3)
    assert x[0] == pytest.approx(100.0 * math.cos(0.3)) and y[0] == pytest.approx(100.0 * math.sin(0.3))


@pytest.mark.parametrize("delta", [0.05, 0.2, -0.4])
def test_bicycle_turns_on_a_circle_of_radius_wheelbase_over_tan_delta(delta):
    wb = 2.8
    r = wb / math.tan(abs(delta))
    x, y, yaw, v = (np.array([q]) for q in (0.0, 0.0, 0.0, 8.0))
    pts = []
    for _ in range(400):
        x, y, yaw, v = bicycle(x, y, yaw, v, np.zeros(1), np.array([delta]), np.array([wb]), 0.1)
        pts.append((x[0], y[0]))
    pts = np.array(pts)
    centre = np.array([0.0, math.copysign(r, delta)])  # the rear axle starts at the origin heading east
    np.testing.assert_allclose(np.hypot(*(pts - centre).T), r, rtol=1e-3)


def test_bicycle_never_reverses():
    x, _, _, v = bicycle(*(np.array([q]) for q in (0.0, 0.0, 0.0, 1.0)), np.array([-8.0]), np.zeros(1),
                         np.array([2.8]), 1.0)
    assert v[0] == 0.0 and x[0] == pytest.approx(1.0 / 16.0, abs=0.05)


def test_keeps_lane_centre_and_reaches_target_speed_within_limits():
    w = one_cav(HIGHWAY, "right", 50.0, 10.0)
    states = drive(w, Command(25.0), 20.0)
    assert states[-1].speed_mps == pytest.approx(25.0, abs=0.05)
    acc = np.array([s.accel_mps2 for s in states])
    lim = ControlLimits()
    assert acc.max() <= lim.comfort_accel_mps2 + 1e-9
    assert np.abs(np.diff(acc)).max() <= lim.jerk_mps3 * 0.1 + 1e-9
    assert max(abs(s.y_m) for s in states) < 0.02
    assert states[-1].heading_rad == pytest.approx(0.0, abs=1e-3)


def test_target_accel_magnitude_is_the_limit_and_its_sign_is_ignored():
    w = one_cav(HIGHWAY, "right", 50.0, 20.0)
    states = drive(w, VehicleCommand(target_speed_mps=10.0, target_accel_mps2=-1.0, action=Action.SLOW_DOWN), 6.0)
    decel = -min(s.accel_mps2 for s in states)
    assert decel == pytest.approx(1.0, abs=1e-6)  # a node's negative braking request, read as a 1 m/s^2 limit
    assert states[-1].speed_mps == pytest.approx(14.0, abs=0.3)


def test_stop_brakes_to_a_standstill_and_stays():
    w = one_cav(HIGHWAY, "right", 50.0, 20.0)
    states = drive(w, Command(20.0, 0.0, action=Action.STOP), 10.0)
    assert states[-1].speed_mps == 0.0
    assert -min(s.accel_mps2 for s in states) == pytest.approx(ControlLimits().stop_decel_mps2, abs=1e-6)
    x = states[-1].x_m
    drive(w, Command(20.0, 0.0, action=Action.STOP), 3.0)
    assert w.ego_state(1).x_m == pytest.approx(x)


def test_a_stop_at_a_given_deceleration_holds_it_to_a_standstill():
    w = one_cav(HIGHWAY, "right", 50.0, 10.0)
    x0 = w.ego_state(1).x_m
    states = drive(w, Command(0.0, 6.0, action=Action.STOP), 4.0)
    assert states[-1].speed_mps == 0.0
    # at least 10^2 / (2 * 6) = 8.3 m, and no more than the braking model the rules plan their
    # stops with (firmware_py/planning/braking.py: a period's latency and the 0.6 s build-up at
    # 10 m/s^3) predicts; a P law on the last metres (a_des = -v below 6 m/s) went past it
    assert 10.0 * 10.0 / 12.0 < states[-1].x_m - x0 <= BrakingModel().stopping_distance_m(10.0, 6.0)
    hardest = [s.accel_mps2 for s in states if s.speed_mps > 0.6]
    assert min(hardest) == pytest.approx(-6.0, abs=1e-6) and hardest[-1] == pytest.approx(-6.0, abs=1e-6)


def test_a_held_cav_ignores_its_node_until_its_hold_ends():
    spec = CavSpec(1, "helper", "right", 50.0, 1.0, zone=Zone.NONE, hold_until_s=1.0)
    w = World(HIGHWAY, [spec], [], [], [], time_limit_s=200.0)
    states = drive(w, Command(20.0, 3.0, action=Action.KEEP), 1.0)
    assert max(s.speed_mps for s in states) == pytest.approx(1.0, abs=1e-6)  # the command did nothing
    states = drive(w, Command(20.0, 3.0, action=Action.KEEP), 1.0)
    assert states[-1].speed_mps > 2.0  # from 1.0 s on it is obeyed


def test_no_merge_holds_at_the_merge_hold_line_then_merge_goes():
    layout = build_layout("highway_merge")
    zone = layout.route("ramp").zones[0]
    w = one_cav(layout, "ramp", 60.0, 14.0, Zone.MERGE)
    drive(w, Command(14.0, 0.0, action=Action.NO_MERGE), 20.0)
    c = w._cavs
    front = c.s_c[0] + 0.5 * c.length[0]
    assert w.ego_state(1).speed_mps == 0.0
    assert zone.entry_s_m - 0.6 <= front <= zone.entry_s_m + 0.3
    ctx = w.route_context(1)
    assert ctx.zone is Zone.MERGE and ctx.zone_distance_m == pytest.approx(zone.entry_s_m - c.s_c[0])
    drive(w, Command(14.0, 0.0, action=Action.MERGE), 20.0)
    assert w.route_context(1).route_s_m > layout.lanes["ramp"].length_m + 20.0
    assert abs(w.ego_state(1).y_m) < 0.1  # in the right lane
    assert w.route_context(1).zone is Zone.NONE


def test_yield_stops_at_the_intersection_stop_line():
    layout = build_layout("intersection")
    zone = layout.route("s_to_n").zones[0]
    w = one_cav(layout, "s_to_n", 100.0, 10.0, Zone.INTERSECTION)
    drive(w, Command(10.0, 0.0, action=Action.YIELD), 12.0)
    c = w._cavs
    assert w.ego_state(1).speed_mps == 0.0
    assert zone.entry_s_m - 0.6 <= c.s_c[0] + 0.5 * c.length[0] <= zone.entry_s_m + 0.3
    assert w.ego_state(1).y_m == pytest.approx(-8.0 - 2.3, abs=0.6)  # nose at the stop line, 8 m from the centre


def test_left_turn_follows_the_turning_path():
    layout = build_layout("intersection")
    w = one_cav(layout, "s_to_w", 120.0, 8.0, Zone.INTERSECTION)
    errors = []
    for _ in range(80):
        w.apply_command(1, Command(8.0, 0.0, action=Action.GO))
        w.step(0.1)
        errors.append(abs(float(w._cavs.lateral_offset()[0])))
    assert max(errors) < 0.5
    assert w.ego_state(1).heading_rad == pytest.approx(math.pi, abs=0.1)  # now heading west


def test_lane_change_request_is_level_relative_to_the_route_lane():
    w = one_cav(HIGHWAY, "right", 50.0, 20.0)
    drive(w, Command(20.0, 0.0, LaneChange.LEFT, Action.KEEP), 8.0)
    assert w.ego_state(1).y_m == pytest.approx(3.5, abs=0.1)
    drive(w, Command(20.0, 0.0, LaneChange.LEFT, Action.KEEP), 3.0)
    assert w.ego_state(1).y_m == pytest.approx(3.5, abs=0.1)  # repeating the request does not go further
    drive(w, Command(20.0, 0.0, LaneChange.NONE, Action.KEEP), 8.0)
    assert w.ego_state(1).y_m == pytest.approx(0.0, abs=0.1)  # back to the route's lane
    drive(w, Command(20.0, 0.0, LaneChange.RIGHT, Action.KEEP), 5.0)
    assert w.ego_state(1).y_m == pytest.approx(0.0, abs=0.1)  # no lane to the right: ignored
    drive(w, Command(20.0, 0.0, action=Action.LANE_CHANGE_LEFT), 8.0)
    assert w.ego_state(1).y_m == pytest.approx(3.5, abs=0.1)
    assert w.route_context(1).goal_xy_m[1] == pytest.approx(3.5, abs=0.1)  # the goal lies in the lane driven


def test_route_context_goal_and_completion():
    layout = build_layout("intersection")
    w = World(layout, [CavSpec(1, "ego", "s_to_n", 100.0, 0.0, zone=Zone.INTERSECTION)], [], [], [],
              time_limit_s=100.0, end_s={1: 200.0})
    ctx = w.route_context(1)
    assert ctx.goal_xy_m == pytest.approx((1.75, -150.0 + 125.0), abs=1e-6)  # 25 m ahead on the route
    assert ctx.zone is Zone.INTERSECTION and ctx.zone_distance_m == pytest.approx(42.0) and not ctx.in_zone
    assert w.route_context(1, lookahead_m=10.0).goal_xy_m[1] == pytest.approx(-40.0)
    goal = ctx.as_ego_goal()
    assert goal.zone is Zone.INTERSECTION and goal.goal_xy_m == ctx.goal_xy_m
    assert w.route_completion(1) == 0.0
    drive(w, Command(10.0, 0.0, action=Action.GO), 30.0)
    assert w.route_completion(1) == 1.0 and w.cavs[1].finished and w.done
    assert 1 not in {u.id for u in w.road_users()}  # a finished CAV leaves the road
