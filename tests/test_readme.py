"""The README's Python example runs as written."""

import os
import re
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

README = Path(__file__).resolve().parents[1] / "README.md"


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
