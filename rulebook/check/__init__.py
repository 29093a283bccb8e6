"""`rulebook check`: lemmas about a controller, proved by z3 and falsified by simulated trajectories.

Data flow: a lemma file (proofs/*.rb) -> IR with `LemmaIR`s (typecheck.py) -> the step program
(program.py: fields and definitions at x_t and x_{t+dt}) -> a one-step model (models.py) -> z3
queries, one per case, each in a subprocess with a hard timeout (engine.py, solver.py) ->
counterexamples replayed numerically (replay.py) -> hypothesis falsification (falsify.py).
"""
