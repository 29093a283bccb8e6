"""One worker of a shared task queue over a study's runs and cells: how seeds 2 and 3 of results/STUDY
were produced, and how to finish a study from another checkout (the pinned one) on several cores.

    PYTHONPATH=<checkout> python scripts/study_queue.py --worker A --name STUDY --results R --work W [--seeds 4] ...
    (start one per core, each with its own --worker name; the same study flags as `rulebook study`)

Data flow: the study's flags -> `StudySpec` -> the task list, seed by seed in the order given: each arm's
training, then each (arm, fog) cell -> a worker claims a task by creating `<results>/claims/<task>` with
O_EXCL (so no task runs twice, whatever the number of workers) -> `train` (resumes an unfinished run) /
`cached_or_driven` (a cell waits until its run is finished; content-keyed, so a cell already there is
read back) -> the run's small files into RESULTS/NAME/runs, the wall time into log.jsonl. It writes no
tables: `rulebook eval --from-cells RESULTS/NAME` does, from the cells (the balanced prefix).

It imports `safeperc` from wherever Python finds it: to run a pinned checkout's code, put that checkout
first on PYTHONPATH (a script's own folder, not the working directory, is what Python puts on sys.path,
and an editable install elsewhere is found next). A claim left by a killed worker stays: delete the
claim files of the tasks it had not finished (a cell without its fogF.json, a run without its
detector.pt at the last epoch) before starting again.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.append(str(Path(__file__).resolve().parents[1]))  # after PYTHONPATH: a pinned checkout comes first


def tasks_of(spec, seeds) -> list[tuple[str, str, int, float | None]]:
    """("train", arm, seed, None) for every arm, then ("cell", arm, seed, fog), seed by seed."""
    out: list[tuple[str, str, int, float | None]] = []
    for seed in seeds:
        out += [("train", arm, seed, None) for arm in spec.arms]
        out += [("cell", arm, seed, fog) for arm in spec.arms for fog in spec.fogs]
    return out


def claim(claims: Path, task, worker: str) -> bool:
    """Create the task's claim file; False when another worker (or an earlier run) has it."""
    claims.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(claims / "_".join(str(x) for x in task), os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return False
    os.write(fd, worker.encode())
    os.close(fd)
    return True


def main(argv: list[str] | None = None) -> int:
    import torch

    from safeperc.detector.checkpoint import load_policy
    from safeperc.rl.books import closed_loop_book
    from safeperc.rl.evaluate import Model, cached_or_driven, eval_scenarios
    from safeperc.rl.runs import DETECTOR, LAST, write_text_atomic
    from safeperc.rl.study import SMALL_FILES, _log, add_arguments, run_finished, spec_from_args
    from safeperc.rl.train import train

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    parser.add_argument("--worker", required=True, help="this worker's name (written into its claim files)")
    parser.add_argument("--wait", type=float, default=20.0,
                        help="seconds between checks while a cell waits for its run")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    spec = spec_from_args(args)
    root, work = spec.root, Path(spec.work) / spec.name
    config = spec.train_config(spec.arms[0], spec.seeds[0])
    book = closed_loop_book(config.rules, config.controller_rules)
    rule_files = [config.rules] if book.controller is book.reward else [config.rules, config.controller_rules]
    scenarios = eval_scenarios(book, spec.episodes)
    for task in tasks_of(spec, spec.seeds):
        if not claim(root / "claims", task, args.worker):
            continue
        kind, arm, seed, fog = task
        name = spec.run_name(arm, seed)
        folder = work / name
        if kind == "train":
            if not run_finished(folder, spec.epochs):
                t0 = time.perf_counter()
                train(spec.train_config(arm, seed), folder, resume=(folder / LAST).is_file(), progress=False)
                _log(root, event="train", name=name, seconds=round(time.perf_counter() - t0, 1))
            for small in SMALL_FILES:
                if (folder / small).is_file():
                    write_text_atomic(root / "runs" / name / small, (folder / small).read_text())
        else:
            while not run_finished(folder, spec.epochs):  # another worker is training it
                time.sleep(args.wait)
            model = Model(name, arm, seed, folder / DETECTOR)
            t0 = time.perf_counter()
            _, driven = cached_or_driven(root, model, lambda m=model: load_policy(m.detector), book, rule_files,
                                         scenarios, fog, spec.eval_steps)
            if driven:
                _log(root, event="cell", name=name, fog=fog, seconds=round(time.perf_counter() - t0, 1))
        print(time.strftime("%H:%M:%S"), args.worker, kind, name, "" if fog is None else f"fog {fog:g}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
