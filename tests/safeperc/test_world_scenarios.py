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
