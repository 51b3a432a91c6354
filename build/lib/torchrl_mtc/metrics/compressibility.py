"""Compressibility of state-action trajectories (paper, section 5.3 and appendix).

The paper rounds each state-action trajectory to one decimal, saves it as an ``.npy``
file and compresses it with bzip2; a smaller file means a more compressible, more
regular behaviour. Sizes are compared per task after dividing by the largest
compressed trajectory among all methods.
"""

from __future__ import annotations

import bz2
import io
from collections.abc import Iterable, Mapping

import numpy as np
import torch
from numpy.typing import ArrayLike, DTypeLike

from torchrl_mtc.metrics._arrays import as_score_dict, to_numpy

__all__ = ["compressed_size", "normalise_by_largest", "trajectory_compressibility"]


def _as_steps(value: ArrayLike | torch.Tensor, name: str) -> np.ndarray:
    array = to_numpy(value)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2:
        raise ValueError(f"{name} has shape {array.shape}: expected [T, dim] or [T].")
    if array.shape[0] == 0:
        raise ValueError(f"empty trajectory: {name} has 0 steps (shape {array.shape}).")
    return array


def compressed_size(
    states: ArrayLike | torch.Tensor,
    actions: ArrayLike | torch.Tensor,
    decimals: int = 1,
    dtype: DTypeLike = np.float64,
) -> int:
    """Size in bytes of one bzip2-compressed, rounded state-action trajectory.

    The trajectory ``x = concat([states, actions], axis=-1)`` of shape
    ``[T, obs_dim + act_dim]`` is cast to ``dtype``, rounded with
    ``numpy.round(x, decimals)``, written row-major (C order, the paper's ``[T, dim]``
    layout, whatever the inputs' memory order) with ``numpy.save`` into an in-memory buffer
    and compressed with ``bz2.compress`` (level 9); the result is
    ``len(bz2.compress(npy_bytes))``.

    The paper uses ``decimals=1`` and ``T = 1000``. The ``.npy`` bytes depend on the dtype
    (a float32 array of the same rounded values has different bytes, and a different
    compressed size, than a float64 one), so every trajectory is cast to one fixed
    ``dtype``, float64 by default. Sizes are comparable only between trajectories of the
    same shape and dtype. Rounding follows ``numpy.round``, so small negative values
    become ``-0.0``, whose bytes differ from ``0.0``, as in the paper's procedure.

    Args:
        states: observations, ``[T, obs_dim]`` or ``[T]``; NumPy array or tensor.
        actions: actions, ``[T, act_dim]`` or ``[T]``; NumPy array or tensor.
        decimals: number of decimals kept by the rounding.
        dtype: floating dtype the trajectory is cast to before rounding and saving.

    Returns:
        The compressed size in bytes.

    Examples:
        >>> import numpy as np
        >>> t = np.arange(1000)
        >>> periodic = compressed_size(np.sin(0.1 * t)[:, None], np.cos(0.1 * t)[:, None])
        >>> noise = compressed_size(*np.random.default_rng(0).normal(size=(2, 1000, 1)))
        >>> periodic < noise
        True
    """
    states = _as_steps(states, "states")
    actions = _as_steps(actions, "actions")
    if states.shape[0] != actions.shape[0]:
        raise ValueError(
            f"states and actions have different lengths: {states.shape[0]} != {actions.shape[0]}."
        )
    if not np.issubdtype(np.dtype(dtype), np.floating):
        raise ValueError(f"dtype must be a floating dtype, got {np.dtype(dtype)}.")
    # np.save keeps the memory order, and a column-major array (pandas' to_numpy) gives other bytes
    trajectory = np.ascontiguousarray(np.concatenate([states, actions], axis=1), dtype=dtype)
    buffer = io.BytesIO()
    np.save(buffer, np.round(trajectory, decimals), allow_pickle=False)
    return len(bz2.compress(buffer.getvalue()))


def trajectory_compressibility(
    trajectories: Iterable[tuple[ArrayLike | torch.Tensor, ArrayLike | torch.Tensor]],
    decimals: int = 1,
    dtype: DTypeLike = np.float64,
) -> np.ndarray:
    """Compressed sizes (see :func:`compressed_size`) of several trajectories.

    Args:
        trajectories: ``(states, actions)`` pairs; a batch of states ``[N, T, obs_dim]``
            and actions ``[N, T, act_dim]`` is passed as ``zip(states, actions, strict=True)``.
        decimals: number of decimals kept by the rounding.
        dtype: floating dtype each trajectory is cast to.

    Returns:
        An int64 array ``[N]`` of compressed sizes in bytes.

    Examples:
        >>> import torch
        >>> states, actions = torch.zeros(3, 1000, 9), torch.zeros(3, 1000, 2)
        >>> trajectory_compressibility(zip(states, actions, strict=True)).shape
        (3,)
    """
    sizes = [compressed_size(s, a, decimals=decimals, dtype=dtype) for s, a in trajectories]
    if not sizes:
        raise ValueError("trajectories is empty: expected at least one (states, actions) pair.")
    return np.asarray(sizes, dtype=np.int64)


def normalise_by_largest(sizes_by_method: Mapping[str, ArrayLike]) -> dict[str, np.ndarray]:
    """Divides compressed sizes by the largest one among all methods, per task.

    For task ``j``: ``normalised[m][i, j] = sizes[m][i, j] / max_{m', i'} sizes[m'][i', j]``,
    so the largest compressed trajectory of each task has size 1.

    Args:
        sizes_by_method: ``{method: sizes}`` with sizes ``[num_trajectories, num_tasks]``,
            or ``[num_trajectories]`` for a single task. Methods may have different
            numbers of trajectories but must cover the same tasks.

    Returns:
        ``{method: normalised sizes}`` with the shapes of the inputs.

    Examples:
        >>> normalise_by_largest({"mtc": [50, 60], "sac": [80, 100]})["mtc"]
        array([0.5, 0.6])
    """
    sizes = as_score_dict(sizes_by_method, "sizes_by_method")
    largest = np.max([array.max(axis=0) for array in sizes.values()], axis=0)
    if np.any(largest <= 0):
        raise ValueError(f"compressed sizes must be positive, got largest sizes {largest}.")
    return {
        method: (array / largest).reshape(np.shape(to_numpy(sizes_by_method[method])))
        for method, array in sizes.items()
    }
