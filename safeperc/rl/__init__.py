"""RL fine-tuning of the detector with rulebook rewards (the paper's Algorithms 1-2, section V-D).

Data flow: config.py (TrainConfig) -> train.py (rollouts in lockstep through perception.py ->
attribution.py -> rewards.py -> one Adam step per epoch with diagnostics; run folders via runs.py) ->
evaluate.py (held-out episodes per model and fog level -> cached cells; outcomes.py: totals,
collision, impact speed, distance) -> stats.py (seed-level intervals) -> report.py (`rulebook eval`:
tables, figures.py's PNGs, JSON) and study.py (`rulebook study`: every arm x seed, resumable, into
results/NAME). books.py lets any rule file be the reward; cli.py registers `rulebook train`,
`rulebook eval` and `rulebook study`.
"""
