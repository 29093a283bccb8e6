"""The PyBullet side of the world: one DIRECT client holding a map's static bodies and actor bodies.

Data flow: traffic.py / frames.py decide where actors are; `Scene.place` moves their bodies with
resetBasePositionAndOrientation (no stepSimulation: kinematics is ours, exact and deterministic);
`Scene.render` hands camera.py the raw buffers. Nothing here knows about rules or scenarios.

Every `Scene` owns its own physics client, so several episodes can live in one process (lockstep
rollouts). Close it (or use it as a context manager) to free the client.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence

import numpy as np
import pybullet

from safeperc.world.actors import RGB, ActorType, Part
from safeperc.world.camera import CameraSpec, render_buffers
from safeperc.world.maps import MapSpec, clutter_layout

HIDDEN_POSITION = (-5000.0, 0.0, -50.0)  # parked out of every view
_DASH_LENGTH, _DASH_GAP, _LINE_WIDTH = 3.0, 6.0, 0.15
_MAX_SHAPES_PER_BODY = 16  # PyBullet segfaults on visual-shape arrays of more than 16 shapes


def _rgba(color: RGB) -> list[float]:
    return [float(color[0]), float(color[1]), float(color[2]), 1.0]


class Scene:
    """A PyBullet DIRECT client with one map built in it."""

    def __init__(self, spec: MapSpec) -> None:
        self.spec = spec
        self.client = pybullet.connect(pybullet.DIRECT)
        self._closed = False
        self._build_static()

    # ---------------------------------------------------------------- static map
    def _body(self, parts: Sequence[tuple[Sequence[float], Sequence[float], RGB]],
              position: Sequence[float]) -> int:
        """One static body from (offset, half_extents, colour) boxes."""
        shape = pybullet.createVisualShapeArray(
            shapeTypes=[pybullet.GEOM_BOX] * len(parts),
            halfExtents=[list(map(float, h)) for _, h, _ in parts],
            visualFramePositions=[list(map(float, o)) for o, _, _ in parts],
            rgbaColors=[_rgba(c) for _, _, c in parts],
            physicsClientId=self.client,
        )
        return pybullet.createMultiBody(0, -1, shape, list(map(float, position)), physicsClientId=self.client)

    def _build_static(self) -> None:
        s = self.spec
        x_lo, x_hi = -100.0, s.length + 200.0
        x_mid, x_half = (x_lo + x_hi) / 2, (x_hi - x_lo) / 2
        road_mid = (s.road_left + s.road_right) / 2
        road_half = (s.road_left - s.road_right) / 2
        walk = s.sidewalk_width
        self._body(
            [
                ((0, 0, -0.06), (x_half, 80.0, 0.05), s.ground_color),
                ((0, road_mid, -0.01), (x_half, road_half, 0.01), s.road_color),
                ((0, s.road_right - walk / 2, 0.0), (x_half, walk / 2, 0.06), s.sidewalk_color),
                ((0, s.road_left + walk / 2, 0.0), (x_half, walk / 2, 0.06), s.sidewalk_color),
            ],
            (x_mid, 0.0, 0.0),
        )
        # Solid edge lines and a solid centre line; dashed lines between lanes of one direction.
        solid_ys = [s.road_right + 0.3, s.road_left - 0.3] + ([0.0] if s.n_oncoming else [])
        self._body(
            [((0, y, 0.002), (x_half, _LINE_WIDTH / 2, 0.002), s.marking_color) for y in solid_ys],
            (x_mid, 0.0, 0.0),
        )
        dashed_ys = [s.road_right + k * s.lane_width for k in range(1, s.n_forward)]
        dashed_ys += [k * s.lane_width for k in range(1, s.n_oncoming)]
        dash_xs = np.arange(x_lo, x_hi, _DASH_LENGTH + _DASH_GAP)
        dashes = [((x, y, 0.002), (_DASH_LENGTH / 2, _LINE_WIDTH / 2, 0.002), s.marking_color)
                  for y in dashed_ys for x in dash_xs]
        for start in range(0, len(dashes), _MAX_SHAPES_PER_BODY):
            self._body(dashes[start:start + _MAX_SHAPES_PER_BODY], (0.0, 0.0, 0.0))
        for item in clutter_layout(s):
            self._body([(p.offset, p.half_extents, item.color if p.paint else p.fixed_color)
                        for p in item.parts], (item.x, item.y, 0.0))

    # ---------------------------------------------------------------- actors
    def add_actor(self, actor_type: ActorType, color: RGB) -> int:
        """Create a hidden body for an actor of `actor_type` painted `color`; returns its body id."""
        parts: tuple[Part, ...] = actor_type.parts
        return self._body([(p.offset, p.half_extents, color if p.paint else p.fixed_color) for p in parts],
                          HIDDEN_POSITION)

    def repaint(self, body_id: int, actor_type: ActorType, color: RGB) -> None:
        """Change the body colour of an actor body (its painted parts only)."""
        for index, part in enumerate(actor_type.parts):
            if part.paint:
                pybullet.changeVisualShape(body_id, -1, shapeIndex=index, rgbaColor=_rgba(color),
                                           physicsClientId=self.client)

    def place(self, body_id: int, x: float, y: float, heading: int = 1) -> None:
        """Put a body's ground centre at (x, y); heading +1 faces +x, -1 faces -x."""
        orientation = (0.0, 0.0, 0.0, 1.0) if heading > 0 else (0.0, 0.0, 1.0, 0.0)
        pybullet.resetBasePositionAndOrientation(body_id, (float(x), float(y), 0.0), orientation,
                                                 physicsClientId=self.client)

    def remove(self, body_id: int) -> None:
        pybullet.removeBody(body_id, physicsClientId=self.client)

    def hide(self, body_id: int) -> None:
        pybullet.resetBasePositionAndOrientation(body_id, HIDDEN_POSITION, (0.0, 0.0, 0.0, 1.0),
                                                 physicsClientId=self.client)

    # ---------------------------------------------------------------- sensing
    def render(self, camera: CameraSpec, ego_front_x: float,
               ego_y: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb, metric depth, seg) seen from an ego whose front bumper is at (ego_front_x, ego_y)."""
        return render_buffers(self.client, camera, ego_front_x, ego_y)

    def close(self) -> None:
        if not self._closed:
            pybullet.disconnect(self.client)
            self._closed = True

    def __enter__(self) -> Scene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        # a forgotten Scene must not leak a physics client for the life of the process
        with contextlib.suppress(Exception):  # at interpreter shutdown pybullet may be gone already
            self.close()
