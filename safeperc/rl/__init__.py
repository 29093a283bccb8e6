"""RL fine-tuning of the detector with rulebook rewards (the paper's Algorithms 1-2, section V-D).

Data flow: config.py (TrainConfig) -> train.py (rollouts in lockstep -> attribution.py -> rewards.py ->
one Adam step per epoch, run folder) -> evaluate.py + report.py (held-out episodes per fog level ->
Tables I-III with bootstrap CIs) -> figures.py (PNG); books.py lets any rule file be the reward;
cli.py registers `rulebook train` and `rulebook eval`.
"""
