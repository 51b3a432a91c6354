"""Reading run folders: ``config.yaml``, ``metrics.csv`` and the CSVs of ``recipes/evaluate.py``.

A run folder is any folder with a ``config.yaml`` and a ``metrics.csv``; ``evaluate.py`` adds
``robustness*.csv``, ``compressibility.csv``, ``predictability.csv``, ``trajectory.csv`` and
``episode.mp4`` beside them.
"""

from __future__ import annotations

import csv
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

__all__ = [
    "DualLog",
    "Run",
    "evaluation_rows",
    "find_runs",
    "read_csv",
    "read_dual_logs",
    "read_paper_table",
    "read_preregistration",
    "read_trajectory",
    "robustness_rows",
    "run_folders",
    "task_name",
]

PAPER_COLUMNS = ("task", "method", "mean", "ci", "seeds", "steps")


def note(message: str) -> None:
    """Tells on stderr what was left out of an analysis, or why a result may mislead."""
    print(message, file=sys.stderr)


@dataclass
class Run:
    """One training run, with its final evaluation."""

    folder: Path
    task: str
    method: str
    seed: int
    final_return: float
    final_success: float | None
    #: frames of the final evaluation
    frames: int
    #: ``{frames: eval_return}`` of every evaluation during training
    evaluations: dict[int, float]


@dataclass
class DualLog:
    """The dual's settings and training-log rows (those with ``alpha`` and ``bound``) of one run."""

    task: str
    method: str
    seed: int
    alpha_init: float
    alpha_lr: float
    target_bound: float
    #: the ``metrics.csv`` rows, as read
    rows: list[dict[str, str]] = field(default_factory=list)


def read_csv(path: Path) -> list[dict[str, str]]:
    """The rows of the CSV file ``path``, as strings."""
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def run_folders(root: Path) -> list[Path]:
    """Every folder under ``root`` with a ``config.yaml`` and a ``metrics.csv``, evaluated or not."""
    return [path.parent for path in sorted(root.rglob("config.yaml")) if (path.parent / "metrics.csv").exists()]


def task_name(config: DictConfig) -> str:
    """The run's task; runs trained with distractors count as their own task."""
    distractors = OmegaConf.select(config, "perturbation.distractor_dim", default=0) or 0
    return config.env.name + (f" ({distractors} distractors)" if distractors else "")


def find_runs(root: Path, frames: int | None = None) -> list[Run]:
    """The runs under ``root``: folders with ``config.yaml`` and an evaluated ``metrics.csv``.

    With ``frames``, a run's final evaluation is the one at ``frames`` (runs not evaluated there
    are left out, with a note) and its learning curve stops there.

    Examples:
        >>> runs = find_runs(Path("docs/results/walker_stand/runs"))
        >>> sorted({(r.method, r.seed) for r in runs})[:2]
        [('mtc_fast_dual', 0), ('mtc_fast_dual', 1)]
    """
    runs = []
    for folder in run_folders(root):
        config = OmegaConf.load(folder / "config.yaml")
        evaluated = [row for row in read_csv(folder / "metrics.csv") if row.get("eval_return")]
        if frames is not None:
            evaluated = [row for row in evaluated if int(row["frames"]) <= frames]
            if not evaluated or int(evaluated[-1]["frames"]) != frames:
                note(f"skipping {folder}: no evaluation at {frames} frames yet")
                continue
        if not evaluated:
            note(f"skipping {folder}: metrics.csv has no evaluation yet")
            continue
        success = evaluated[-1].get("eval_success")
        runs.append(
            Run(
                folder,
                task_name(config),
                config.algo.name,
                int(config.seed),
                float(evaluated[-1]["eval_return"]),
                float(success) if success else None,
                int(evaluated[-1]["frames"]),
                {int(row["frames"]): float(row["eval_return"]) for row in evaluated},
            )
        )
    return runs


def evaluation_rows(runs: Sequence[Run], name: str) -> Iterator[dict[str, str]]:
    """The rows of the ``name`` CSV (``evaluate.py``) of every run that has one, runs in folder order."""
    for folder in sorted({r.folder for r in runs}):
        if (folder / name).exists():
            yield from read_csv(folder / name)


def robustness_rows(runs: Sequence[Run]) -> Iterator[dict[str, str]]:
    """The rows of every ``robustness*.csv`` of each run: ``robustness.csv`` and any further sweeps
    saved beside it (say ``robustness_rwrl.csv``), each perturbation in one file only.

    Raises:
        ValueError: when a run has one perturbation in two files.
    """
    for folder in sorted({r.folder for r in runs}):
        seen: dict[str, Path] = {}
        for path in sorted(folder.glob("robustness*.csv")):
            rows = read_csv(path)
            for perturbation in sorted({row["perturbation"] for row in rows}):
                if perturbation in seen:
                    raise ValueError(
                        f"{folder} has the {perturbation} sweep in both {seen[perturbation].name} and "
                        f"{path.name}; keep one, or its episodes would count twice."
                    )
                seen[perturbation] = path
            yield from rows


def read_trajectory(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(states, actions)`` of a run's ``trajectory.csv``, ``[steps, dims]`` each."""
    rows = read_csv(folder / "trajectory.csv")
    columns = list(rows[0])
    states = np.array([[float(row[c]) for c in columns if c.startswith("state_")] for row in rows])
    actions = np.array([[float(row[c]) for c in columns if c.startswith("action_")] for row in rows])
    return states, actions


def read_dual_logs(folders: Sequence[Path], frames: int | None = None) -> list[DualLog]:
    """The dual's log of every regularised run among ``folders`` (runs without ``algo.alpha_lr`` or
    without a logged ``alpha`` and ``bound`` after an update are left out); ``frames`` stops each
    log there. It reads the training logs only, so a run counts before its first evaluation."""
    logs = []
    for folder in folders:
        config = OmegaConf.load(folder / "config.yaml")
        rows = [
            row for row in read_csv(folder / "metrics.csv")
            if row.get("alpha") and row.get("bound") and 0 < int(row["updates"])
            and (frames is None or int(row["frames"]) <= frames)
        ]
        if not rows or "alpha_lr" not in config.algo:
            continue
        logs.append(DualLog(
            task_name(config), config.algo.name, int(config.seed), float(config.algo.alpha_init),
            float(config.algo.alpha_lr), float(config.algo.target_bound), rows,
        ))
    return logs


def read_preregistration(path: Path) -> DictConfig:
    """The hypotheses file, checked: ``task``, ``method``, ``baseline``, ``seeds``, ``test.alpha``,
    ``test.adjustment: holm`` and ``hypotheses`` of ``id``, ``metric``, ``at``, ``better``.

    Raises:
        ValueError: naming the key that is missing or has a value not offered.
    """
    plan = OmegaConf.load(path)
    for key in ("task", "method", "baseline", "seeds", "test.alpha", "test.adjustment", "hypotheses"):
        if OmegaConf.select(plan, key) is None:
            raise ValueError(f"{path} has no {key!r}; a preregistration needs task, method, baseline, seeds, "
                             f"test.alpha, test.adjustment and hypotheses.")
    if plan.test.adjustment != "holm":
        raise ValueError(f"{path}: test.adjustment is {plan.test.adjustment!r}; only 'holm' is offered.")
    for hypothesis in plan.hypotheses:
        if hypothesis.get("better") not in ("higher", "lower"):
            raise ValueError(f"{path}: hypothesis {hypothesis.get('id')} has better={hypothesis.get('better')!r}; "
                             f"it must be 'higher' or 'lower'.")
    return plan


def read_paper_table(path: Path) -> dict[tuple[str, str], dict[str, str]]:
    """``(task, method) -> row`` of a CSV of published scores (``docs/results/paper_table1.csv``).

    Raises:
        ValueError: when it is empty or lacks one of the columns task, method, mean, ci, seeds, steps.
    """
    reference = {(row["task"], row["method"]): row for row in read_csv(path)}
    missing = set(PAPER_COLUMNS) - set(next(iter(reference.values()), {}))
    if not reference or missing:
        raise ValueError(f"{path} needs the columns task, method, mean, ci, seeds, steps; missing {sorted(missing)}.")
    return reference
