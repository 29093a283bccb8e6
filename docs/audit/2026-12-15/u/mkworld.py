import numpy as np

np.savez('/work/wt/attacks/u/kmh.npz', **{
  'ego.v': np.array([60.0]), 'ego.a': np.array([0.0]), 'ego.heading': np.array([45.0]), 'ego.t_green': np.array([2.0]),
  'obj.d': np.array([[0.05]]), 'obj.v': np.array([[10.0]]), 'obj.valid': np.array([[True]])})
