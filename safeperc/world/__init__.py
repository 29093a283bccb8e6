"""The PyBullet world: maps, actors, scenarios, the ego's sensors, and the paper's closed loop.

Data flow:
  maps.py / actors.py (what exists) -> scenarios.py (a seeded episode start) -> traffic.py + scene.py
  (who moves where, PyBullet bodies) -> camera.py (rgb, metric depth, seg -> exact 2D boxes, fog:
  `Frame`) -> perception (ground truth or a detector: `Box3D`s) -> schema.py (`boxes_to_state`, the
  rulebook world schema) -> book.control (the rule file's controller) -> kinematics.py (exact ego
  step) -> book.score (per-state violations). loop.py runs that loop (`Episode`, `run_episode`);
  frames.py renders random static scenes for detector data (`sample_frames`).

Public contract (other packages depend on these names):
  CLASSES                      detector class names; index = class id everywhere
  camera.Frame, CameraSpec     a sensor record and the camera intrinsics/mounting
  sample_frames(...)           random detector-training frames
  schema.Box3D, boxes_to_state, world_state, stack_states, LaneFrame
  camera.box_from_detection    2D box + depth + radar speed -> Box3D
  loop.Episode, step_lockstep, run_episode, EpisodeResult, ground_truth, blind
  loop.contact_states, collided, first_collision, Collision, EpisodeOver   (what a collision is)
  scenarios.FAMILIES (= PAPER_FAMILIES + PERCEPTION_FAMILIES), make_scenario; maps.MAPS
  rules.DEFAULT_RULES (rules/repaired.rb), PAPER_RULES, rule_file
The perception stack (radar, fusion, tracker) is safeperc.perception.
"""

from safeperc.world.actors import CLASSES, PEDESTRIAN_CLASS
from safeperc.world.camera import CameraSpec, Frame, apply_fog, box_from_detection, fog_extinction
from safeperc.world.frames import sample_frames
from safeperc.world.loop import (
    Collision,
    Episode,
    EpisodeOver,
    EpisodeResult,
    StepRecord,
    blind,
    collided,
    contact_states,
    first_collision,
    ground_truth,
    run_episode,
    step_lockstep,
)
from safeperc.world.maps import MAPS
from safeperc.world.rules import DEFAULT_RULES, PAPER_RULES, rule_file
from safeperc.world.scenarios import (
    EGO_LENGTH,
    FAMILIES,
    PAPER_FAMILIES,
    PERCEPTION_FAMILIES,
    Scenario,
    make_scenario,
)
from safeperc.world.schema import Box3D, LaneFrame, boxes_to_state, stack_states, world_state

__all__ = [
    "CLASSES", "DEFAULT_RULES", "EGO_LENGTH", "FAMILIES", "MAPS", "PAPER_FAMILIES", "PAPER_RULES",
    "PEDESTRIAN_CLASS", "PERCEPTION_FAMILIES", "Box3D", "CameraSpec", "Collision", "Episode", "EpisodeOver",
    "EpisodeResult", "Frame", "LaneFrame", "Scenario", "StepRecord", "apply_fog", "blind", "box_from_detection",
    "boxes_to_state", "collided", "contact_states", "first_collision", "fog_extinction", "ground_truth",
    "make_scenario", "rule_file", "run_episode", "sample_frames", "stack_states", "step_lockstep", "world_state",
]
