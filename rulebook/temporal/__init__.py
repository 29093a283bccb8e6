"""Temporal semantics of rules: the time axis of a world and formulas over it (docs/temporal.md).

Data flow: world dict -> timeline.timeline_of (layout, validation: a Timeline of ragged episodes)
-> objects.track_objects (obj.* by obj.id) -> stl.robustness / stl.satisfied (vectorized, on the
kernels of windows.py or windows_torch.py; stl.reference_* is the oracle) -> per-sample values;
online: monitor.Monitor consumes one state per step and returns each value once it is decided.
The rule language does not lower onto this package yet (see docs/temporal.md, last section).
"""
