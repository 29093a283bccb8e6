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
  scenarios.FAMILIES, make_scenario; maps.MAPS
"""

from safeperc.world.actors import CLASSES, PEDESTRIAN_CLASS
from safeperc.world.camera import CameraSpec, Frame, apply_fog, box_from_detection, fog_extinction
from safeperc.world.frames import sample_frames
from safeperc.world.loop import (
    Episode,
    EpisodeResult,
    StepRecord,
    blind,
    ground_truth,
    run_episode,
    step_lockstep,
)
from safeperc.world.maps import MAPS
from safeperc.world.scenarios import EGO_LENGTH, FAMILIES, Scenario, make_scenario
from safeperc.world.schema import Box3D, LaneFrame, boxes_to_state, stack_states, world_state

__all__ = [
    "CLASSES", "EGO_LENGTH", "FAMILIES", "MAPS", "PEDESTRIAN_CLASS", "Box3D", "CameraSpec", "Episode",
    "EpisodeResult", "Frame", "LaneFrame", "Scenario", "StepRecord", "apply_fog", "blind",
    "box_from_detection", "boxes_to_state", "fog_extinction", "ground_truth", "make_scenario", "run_episode",
    "sample_frames", "stack_states", "step_lockstep", "world_state",
]
