"""Input conversion and validation shared by the metrics modules."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from numpy.typing import ArrayLike


def to_numpy(value: ArrayLike | torch.Tensor) -> np.ndarray:
    """Returns ``value`` as a NumPy array, detaching and moving tensors to the CPU."""
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    return np.asarray(value)


def as_score_dict(scores: Mapping[str, ArrayLike], name: str = "scores") -> dict[str, np.ndarray]:
    """Validates a ``{method: array}`` mapping of per-task samples.

    Each array is ``[num_samples, num_tasks]`` (samples are seeds or trajectories), or
    ``[num_samples]`` for a single task. All methods must cover the same number of tasks.
    The arrays are returned as 2-D float64 arrays ``[num_samples, num_tasks]``.
    """
    if not scores:
        raise ValueError(f"{name} is empty: expected at least one method.")
    result = {}
    for method, value in scores.items():
        array = to_numpy(value).astype(np.float64)
        if array.ndim == 1:
            array = array[:, None]
        if array.ndim != 2:
            raise ValueError(
                f"{name}[{method!r}] has shape {array.shape}: expected "
                "[num_samples, num_tasks] or [num_samples]."
            )
        if array.shape[0] == 0:
            raise ValueError(f"{name}[{method!r}] has no samples (shape {array.shape}).")
        result[method] = array
    num_tasks = {method: array.shape[1] for method, array in result.items()}
    if len(set(num_tasks.values())) > 1:
        raise ValueError(f"{name} methods cover different numbers of tasks: {num_tasks}.")
    return result
