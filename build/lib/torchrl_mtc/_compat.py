"""What lets files written by earlier versions of torchrl-mtc load: each entry names the files
that need it and the release that drops it."""

from __future__ import annotations

from collections.abc import Collection, Mapping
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


#: The MTC settings that a SAC run folder's ``config.yaml`` holds from when ``configs/algo/sac.yaml``
#: inherited ``mtc.yaml`` (tests/fixtures/run_folder_sac_f902ca6).
FORMER_SAC_MTC_SETTINGS = frozenset(
    {"bound_weight", "target_bound", "alpha_init", "alpha_lr", "fused_predictor_pass", "stored_action_bound"}
)


def without_former_sac_settings(algo: Mapping[str, Any], accepts: Collection[str]) -> dict[str, Any]:
    """``algo`` without the MTC settings a run folder of an earlier release holds for a preset
    that does not take them (``accepts``: the preset's loss arguments).

    Needed by ``tests/fixtures/run_folder_sac_f902ca6``. Removed in 0.2.0.
    """
    return {key: value for key, value in algo.items() if key in accepts or key not in FORMER_SAC_MTC_SETTINGS}
