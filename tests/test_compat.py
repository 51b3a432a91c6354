"""The shims of ``torchrl_mtc/_compat.py``: what each lets load, and that none outlives its release."""

import re
from pathlib import Path

import pytest
import torch
from torch import nn

import torchrl_mtc
from tests._factories import small_loss

OLD_CHECKPOINT = (
    Path(__file__).parent / "fixtures" / "run_folder_b472fd5" / "checkpoints" / "checkpoint_000000000300.pt"
)


def test_a_loss_state_saved_without_the_estimators_discount_keeps_the_built_one():
    assert "_value_estimator.gamma" not in torch.load(OLD_CHECKPOINT, weights_only=True)["loss"]
    saved = small_loss(gamma=0.5).state_dict()
    del saved["_value_estimator.gamma"]

    loss = small_loss(gamma=0.9)
    loss.load_state_dict(saved)
    assert loss.gamma == pytest.approx(0.9)
    assert torch.equal(loss.log_tc_alpha, saved["log_tc_alpha"])

    # the same inside a larger module, whose keys carry a prefix
    parent = nn.ModuleDict({"loss": small_loss(gamma=0.9)})
    parent.load_state_dict({f"loss.{key}": value for key, value in saved.items()})
    assert parent["loss"].gamma == pytest.approx(0.9)


def test_no_shim_outlives_its_release():
    release = tuple(int(number) for number in re.findall(r"\d+", torchrl_mtc.__version__)[:3])
    assert release < (0, 2, 0), (
        "torchrl_mtc/_compat.py: keep_discount_of_older_loss_state is removed in 0.2.0"
    )
