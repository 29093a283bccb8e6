"""scenarios.py: reproducible from the seed, and the lemmas' assumptions hold at t = 0."""

import numpy as np
import pytest

from safeperc.world.maps import MAPS, get_map, lane_center
from safeperc.world.scenarios import EGO_LENGTH, FAMILIES, make_scenario, required_clearance
from safeperc.world.scene import Scene
from safeperc.world.schema import Box3D, LaneFrame, in_path
from safeperc.world.traffic import Traffic

PARAMS = {"a_brake": 3.0, "a_max": 2.0, "v_lim": 15.0, "dt": 0.1}


@pytest.mark.parametrize("family", FAMILIES)
def test_same_seed_same_scenario(family):
    assert make_scenario(family, "train", 3, PARAMS) == make_scenario(family, "train", 3, PARAMS)
    assert make_scenario(family, "train", 3, PARAMS) != make_scenario(family, "train", 4, PARAMS)


@pytest.mark.parametrize("family", FAMILIES)
def test_initial_states_respect_the_lemmas(family):
    """Ego at <= v_lim, every in-path object beyond its clearance, no in-path vehicle moving backwards."""
    for map_name in MAPS:
        spec = MAPS[map_name]
        lane = LaneFrame(spec.lane_width, EGO_LENGTH)
        for seed in range(10):
            sc = make_scenario(family, map_name, seed, PARAMS)
            assert 0 <= sc.ego_speed <= (sc.v_lim or PARAMS["v_lim"])
            ego_y = lane_center(spec, sc.ego_lane)
            for spawn in sc.spawns:
                gap = spawn.x - spawn.actor_type.length / 2
                box_y = spawn.y - ego_y
                box = Box3D((spawn.x, box_y, 1.0), (spawn.actor_type.length, spawn.actor_type.width, 2.0),
                            spawn.speed * spawn.heading, 0 if spawn.actor_type.is_vehicle else 4)
                if in_path(box, lane):
                    c = required_clearance(sc.ego_speed, spawn.speed, PARAMS["a_brake"],
                                           spawn.actor_type.a_brake, spawn.actor_type.is_vehicle)
                    assert gap > c, (family, map_name, seed)
                    assert spawn.heading == 1


def test_families_put_what_they_promise_in_the_ego_lane():
    for seed in range(5):
        kinds = {}
        for family in FAMILIES:
            sc = make_scenario(family, "eval", seed, PARAMS)
            ego_y = lane_center(MAPS["eval"], sc.ego_lane)
            kinds[family] = [s.behaviour for s in sc.spawns if abs(s.y - ego_y) < 0.5]
        assert kinds["lead_brake"] == ["drive"] and kinds["stopped_vehicle"] == ["parked"]
        assert kinds["empty_road"] == [] and kinds["distractors"] == []
        assert [s.behaviour for s in make_scenario("ped_crossing", "eval", seed, PARAMS).spawns][0] == "cross"


def test_vehicles_never_brake_harder_than_their_limit():
    sc = make_scenario("distractors", "train", 1, PARAMS)
    with Scene(get_map("train")) as scene:
        traffic = Traffic(sc.spawns, scene)
        limits = np.array([s.actor_type.a_brake for s in sc.spawns])
        for _ in range(100):
            traffic.step(0.1, 1.75)
            assert (traffic.accel >= -limits - 1e-12).all()
            assert (traffic.speed >= 0).all()


def test_bad_requests_are_refused():
    with pytest.raises(ValueError, match="unknown scenario"):
        make_scenario("moon_landing", "train", 0, PARAMS)
    with pytest.raises(ValueError, match="unknown map"):
        make_scenario("lead_brake", "mars", 0, PARAMS)
    with pytest.raises(ValueError, match="a_brake"):
        make_scenario("lead_brake", "train", 0, {**PARAMS, "a_brake": 7.0})
    with pytest.raises(ValueError, match="needs rule parameters"):
        make_scenario("lead_brake", "train", 0, {"a_brake": 3.0})


def test_clearance_is_the_rule_files():
    """c_i comes from rules/repaired.rb through rulebook's API (hand-checked values of the paper's c_i)."""
    from safeperc.world.scenarios import clearance

    c = clearance(PARAMS, [15.0, 15.0, 5.0, 12.0], [10.0, 0.0, 15.0, 0.0], [8.0, 10.0, 8.0, 8.0],
                  [True, False, True, True])
    assert np.allclose(c, [15**2 / 6 - 10**2 / 16, 15**2 / 6, 0.0, 12**2 / 6])
    assert clearance({**PARAMS, "a_brake": 2.0}, 10.0, 0.0, 8.0, False) == pytest.approx(25.0)


def test_perception_families_do_what_they_say():
    """fog_stopped_vehicle: ego at v_lim, a parked vehicle 80-140 m ahead; highway: its own v_lim above
    the file's; cut_in: a vehicle in the adjacent lane with a lane change into the ego's; ped_behind_parked:
    ego in lane 0, a van off the road, a pedestrian behind it (farther along x) that crosses."""
    spec = MAPS["eval"]
    for seed in range(5):
        sc = make_scenario("fog_stopped_vehicle", "eval", seed, PARAMS)
        assert sc.ego_speed == PARAMS["v_lim"] and 80.0 <= sc.spawns[0].x - sc.spawns[0].actor_type.length / 2 <= 140
        hw = make_scenario("highway_lead_brake", "eval", seed, PARAMS)
        assert hw.v_lim in (20.0, 22.5, 25.0) and hw.ego_speed == hw.v_lim
        assert hw.spawns[0].actor_type.name != "motorbike" and hw.spawns[0].brake is not None
        ci = make_scenario("cut_in", "eval", seed, PARAMS)
        ego_y = lane_center(spec, ci.ego_lane)
        lc = ci.spawns[0].lane_change
        assert lc is not None and lc.to_y == ego_y and abs(abs(ci.spawns[0].y - ego_y) - spec.lane_width) < 1e-9
        pb = make_scenario("ped_behind_parked", "eval", seed, PARAMS)
        van, ped = pb.spawns[0], pb.spawns[1]
        assert pb.ego_lane == 0 and van.behaviour == "parked" and ped.behaviour == "cross"
        assert van.y + van.actor_type.width / 2 < spec.road_right and ped.x > van.x + van.actor_type.length / 2


def test_pedestrian_behind_the_van_is_hidden_at_first():
    """At t = 0 the camera shows no pixel of the pedestrian and the radar gives it no return."""
    import rulebook
    from safeperc.world.loop import Episode
    from safeperc.world.rules import DEFAULT_RULES

    book = rulebook.load(DEFAULT_RULES)
    for seed in range(3):
        with Episode(book, make_scenario("ped_behind_parked", "eval", seed, book.params)) as ep:
            frame = ep.observe()
            ped_body = ep._traffic.body_ids[1]
            assert ped_body not in frame.body_ids.tolist()
            assert 1 not in frame.radar.actor.tolist()
