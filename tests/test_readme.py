"""The README's Python examples run as written, and its quick start learns."""

import csv
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


@pytest.mark.slow
def test_readme_loss_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    example = next(block for block in blocks if "MTCLoss(" in block)
    namespace = {"__name__": "readme"}
    exec(compile(example, str(README), "exec"), namespace)
    printed = capsys.readouterr().out
    assert re.search(r"bound -?\d+\.\d+ +alpha \d\.\d+e[-+]\d+ +Q -?\d+\.\d+", printed), printed
    stored = set(namespace["replay"][:].keys(True, True))  # only what the loss reads, and the ids
    assert {"observation", "action", ("next", "reward"), ("collector", "traj_ids")} <= stored
    assert not stored & {"z", "z_loc", "z_scale", "loc", "scale", "action_log_prob"}


def test_readme_perturbation_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    example = next(block for block in blocks if "apply_perturbations(" in block)
    namespace: dict = {}
    exec(compile(example, str(README), "exec"), namespace)
    assert namespace["env"].rollout(3).shape == (3,)


def quickstart_overrides() -> list[str]:
    """The Hydra overrides of the Makefile's ``QUICKSTART``."""
    makefile = (ROOT / "Makefile").read_text().replace("\\\n", " ")
    return re.search(r"^QUICKSTART := (.*)$", makefile, flags=re.M).group(1).split()


@pytest.mark.slow
def test_quickstart_settings_learn_to_balance(tmp_path):
    # `make quickstart` cut to 3000 frames: 1000 random ones, then 2000 updates
    shorter = ["collector.total_frames=3000", "eval.interval_frames=1000", "checkpoint.interval_frames=3000"]
    replaced = {override.partition("=")[0] for override in shorter}
    kept = [override for override in quickstart_overrides() if override.partition("=")[0] not in replaced]
    command = [sys.executable, str(ROOT / "recipes" / "mtc_sac.py"), *kept, *shorter, f"hydra.run.dir={tmp_path}"]
    env = {**os.environ, "RL_WARNINGS": "0", "OMP_NUM_THREADS": "1"}
    result = subprocess.run(command, capture_output=True, text=True, timeout=900, env=env, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-4000:]
    with open(tmp_path / "metrics.csv", newline="") as handle:
        returns = {int(row["frames"]): float(row["eval_return"]) for row in csv.DictReader(handle) if row["eval_return"]}
    assert sorted(returns) == [1000, 2000, 3000]
    untrained = returns[1000]  # the last random frame: no update yet
    assert max(returns[2000], returns[3000]) >= 3 * untrained, returns
