"""Backends: each a small module, each a table from IR op to an implementation.

reference (pure Python, one state, the oracle) - numpy and torch (vectorized over states x objects,
sharing vectorized.py) - sympy (Piecewise forms, LaTeX) - z3 (real-arithmetic terms for proofs).
"""
