"""`rulebook check`: lemmas about a controller, proved by z3 and falsified by simulated trajectories.

Data flow: a lemma file (proofs/*.rb) -> IR with `LemmaIR`s (typecheck.py) -> the step program
(program.py: fields and definitions at x_t and x_{t+dt}, each body's travel) -> a one-step model
(models.py) -> z3 queries, one per case (a citing lemma's first without its nonlinear definitions),
in one forked process per lemma with a hard timeout per query (engine.py, solver.py) ->
counterexamples replayed numerically (replay.py) -> hypothesis falsification (falsify.py).
"""
