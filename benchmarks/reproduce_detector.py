"""Re-run the command recorded in the shipped checkpoint and check the new model's quality matches.

Usage: .venv/bin/python benchmarks/reproduce_detector.py [--images 200] [--tolerance 0.1]
Takes as long as the recorded pretraining (about 13 minutes on 2 idle cores) plus evaluation; says
whether the new weights are bit-identical to the shipped ones. Exits 1 when the reproduced AP50 at
fog 0 falls more than `tolerance` below the shipped checkpoint's.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

from safeperc.detector.checkpoint import SHIPPED_CHECKPOINT, load_policy, read_checkpoint
from safeperc.detector.cli import EVAL_SEED
from safeperc.detector.evaluate import evaluate_fogs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=200)
    parser.add_argument("--tolerance", type=float, default=0.1)
    args = parser.parse_args()
    torch.set_num_threads(2)
    command = read_checkpoint(SHIPPED_CHECKPOINT)["meta"]["command"]
    words = shlex.split(command)[1:]  # drop "rulebook"
    out = Path(tempfile.mkdtemp(prefix="reproduce-detector-"))
    if "--out" in words:
        words[words.index("--out") + 1] = str(out)
    else:
        words += ["--out", str(out)]
    # The step budget defines the model; lift the time budget so a loaded machine still reaches it.
    words += ["--minutes", "600"]
    print("running:", "rulebook", shlex.join(words))
    subprocess.run([sys.executable, "-m", "safeperc.detector.cli", *words, "--quiet"], check=True)
    results, weights = {}, {}
    for name, path in (("shipped", SHIPPED_CHECKPOINT), ("reproduced", out / "detector.pt")):
        policy = load_policy(path)
        weights[name] = policy.model.state_dict()
        metrics = evaluate_fogs(policy, "eval", [0.0], args.images, EVAL_SEED)[0.0]
        results[name] = metrics
        print(f"{name:>10}: AP {metrics.AP:.3f}  AP50 {metrics.AP50:.3f}  recall {metrics.recall:.3f}  "
              f"nearest in-path recall {metrics.nearest_in_path_recall:.3f}")
    shipped, reproduced = weights["shipped"], weights["reproduced"]
    identical = shipped.keys() == reproduced.keys() and all(torch.equal(shipped[k], reproduced[k]) for k in shipped)
    # bit-identical needs the recorded thread count and the same CPU kind; the quality must match anyway
    print("weights: bit-identical to the shipped ones" if identical else "weights: differ from the shipped ones")
    shortfall = results["shipped"].AP50 - results["reproduced"].AP50
    ok = shortfall <= args.tolerance
    print("reproduced within tolerance" if ok else "REPRODUCTION FELL SHORT")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
