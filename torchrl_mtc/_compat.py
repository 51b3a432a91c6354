"""What lets files written by earlier versions of torchrl-mtc load: each entry names the files
that need it and the release that drops it."""

from __future__ import annotations

from typing import Any

from torch import nn


def keep_discount_of_older_loss_state(
    loss: nn.Module, state_dict: dict[str, Any], prefix: str, *args: Any
) -> None:
    """Gives a loss state saved before the discount lived in the value estimator the discount
    ``loss`` was built with, the one it trained with.

    A ``register_load_state_dict_pre_hook`` of ``MTCLoss``. Needed by the checkpoints of run
    folders written before commit 9e8e629, ``tests/fixtures/run_folder_b472fd5`` among them.
    Removed in 0.2.0.
    """
    state_dict.setdefault(prefix + "_value_estimator.gamma", loss.value_estimator.gamma.clone())
