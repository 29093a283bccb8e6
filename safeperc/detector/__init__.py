"""The Pix2Seq-style detector: tokenizer -> model -> policy (sample / log_prob / greedy) -> fusion to 3D.

Data flow: dataset.py renders frames from the world -> pretrain.py trains model.py on them ->
checkpoint.py saves/loads `DetectorPolicy` (policy.py) -> evaluate.py measures it per fog level and
fusion.py turns its boxes into the world schema for the controller. cli.py exposes `pretrain` and
`detect`. Import submodules directly; this package imports nothing heavy.
"""
