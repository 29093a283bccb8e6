"""Run folders and recorded data: file names, atomic writes, provenance (code version, file hashes).

Data flow: train.py writes a run folder (config.json, metrics.jsonl, last.pt, detector.pt) through
these helpers; evaluate.py, report.py and study.py read run folders and record provenance with them,
so none of them imports the training loop. One home for "what a run folder is".
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path
from typing import Any

from rulebook.atomic import write_text_atomic
from safeperc.detector.checkpoint import SHIPPED_CHECKPOINT

LAST, DETECTOR, METRICS, CONFIG = "last.pt", "detector.pt", "metrics.jsonl", "config.json"
PROVENANCE = "provenance.json"
REPO_ROOT = Path(__file__).resolve().parents[2]
CODE_DIRS = ("rulebook", "safeperc")  # the packages whose source decides every number of a cell


class RunFolderError(ValueError):
    """The run folder cannot be used as asked (exists without --resume, other settings, ...)."""


def init_path(init: str | None) -> Path:
    """The starting detector of a run: `init`, or the shipped checkpoint when None."""
    return Path(init) if init else SHIPPED_CHECKPOINT


def write_json_atomic(path: Path, data: Any, indent: int | None = None) -> None:
    write_text_atomic(path, json.dumps(data, indent=indent) + "\n")


def read_metrics(out: Path) -> list[dict]:
    """The finished epochs' lines of a run folder's metrics.jsonl ([] when there is none)."""
    path = Path(out) / METRICS
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def source_hash(root: Path = REPO_ROOT) -> str:
    """sha256 over the text of every .py and .lark file of the code packages (sorted by path).

    The code version of a cache key: unlike a commit id it also changes with uncommitted edits."""
    h = hashlib.sha256()
    for package in CODE_DIRS:
        for path in sorted((root / package).rglob("*")):
            if path.suffix in (".py", ".lark") and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(root)).encode())
                h.update(path.read_bytes())
    return h.hexdigest()


def git_commit(root: Path = REPO_ROOT) -> dict[str, Any]:
    """{"commit": HEAD's id or None, "dirty": whether tracked code differs from it} (recorded provenance)."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                timeout=10).stdout.strip() or None
        status = subprocess.run(["git", "status", "--porcelain", "--", *CODE_DIRS], cwd=root,
                                capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit, "dirty": bool(status.strip())}


def provenance(init: str | None) -> dict[str, Any]:
    """What a recorded result was made with: the code's commit and source hash, the starting checkpoint's sha256."""
    start = init_path(init)
    return {**git_commit(), "source_sha256": source_hash(), "init": str(start), "init_sha256": sha256_file(start)}
