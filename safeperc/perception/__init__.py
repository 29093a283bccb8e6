"""Perception as a stack: a simulated radar, camera + radar fusion, and a multi-object tracker.

Data flow, per step of the closed loop (world/loop.py renders the camera and scans the radar):
  2D boxes (a detector's, or the frame's exact ones) + the frame's depth image -> camera measurements
  (fusion.py) <- radar returns associated by azimuth and range (radar.py) -> one measurement per box
  (gap, lateral offset, speed where the radar saw it) -> tracker.py (constant-velocity Kalman filter in
  the ego's odometry frame, gating, confirmation, coasting, deletion) -> the confirmed tracks as
  `Box3D`s -> schema.boxes_to_state -> the rule file's controller. stack.py ties the three together;
  drive.py runs whole episodes through it (lockstep for a detector).

This package imports nothing from safeperc.world at import time (world/camera.py imports radar.py).
"""
