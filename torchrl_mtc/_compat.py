"""Compatibility with files and names of earlier releases, each shim with the release it goes away in."""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

# --- run folders whose algo=sac inherited configs/algo/mtc.yaml; goes away in 0.2.0 ---------------

#: The MTC settings that a SAC run folder's ``config.yaml`` holds from when ``configs/algo/sac.yaml``
#: inherited ``mtc.yaml`` (tests/fixtures/run_folder_sac_f902ca6).
FORMER_SAC_MTC_SETTINGS = frozenset(
    {"bound_weight", "target_bound", "alpha_init", "alpha_lr", "fused_predictor_pass", "stored_action_bound"}
)


def without_former_sac_settings(algo: Mapping[str, Any], accepts: Collection[str]) -> dict[str, Any]:
    """``algo`` without the MTC settings a run folder of an earlier release holds for a preset
    that does not take them (``accepts``: the preset's loss arguments).

    Goes away in 0.2.0, with the run folders of 0.1.0's ``algo=sac``.
    """
    return {key: value for key, value in algo.items() if key in accepts or key not in FORMER_SAC_MTC_SETTINGS}
