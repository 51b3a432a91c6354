"""Predictability of a policy's actions (paper, appendix "Predictability of Policies").

For every horizon ``k``, a model ``q(a_{t+k} | a_t)`` is trained by maximum likelihood
on actions collected with the policy, and its negative log-likelihood on held-out
trajectories is reported: lower means the policy's future actions are easier to
predict from its current action.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from numpy.typing import ArrayLike
from torch import nn

__all__ = ["action_predictability"]


class _GaussianActionModel(nn.Module):
    """MLP mapping ``a_t`` to a diagonal Gaussian over ``a_{t+k}``."""

    def __init__(self, action_dim: int, hidden: int, min_log_std: float, max_log_std: float):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(action_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 2 * action_dim),
        )
        self.min_log_std = min_log_std
        self.max_log_std = max_log_std

    def forward(self, action: torch.Tensor) -> torch.distributions.Normal:
        loc, raw_log_std = self.net(action).chunk(2, dim=-1)
        log_std = self.min_log_std + 0.5 * (self.max_log_std - self.min_log_std) * (
            torch.tanh(raw_log_std) + 1
        )
        return torch.distributions.Normal(loc, log_std.exp())


def _pairs(actions: torch.Tensor, horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
    """All ``(a_t, a_{t+horizon})`` pairs of ``[N, T, A]`` actions, flattened over N and t."""
    action_dim = actions.shape[-1]
    inputs = actions[:, :-horizon].reshape(-1, action_dim)
    targets = actions[:, horizon:].reshape(-1, action_dim)
    return inputs, targets


def _nll(model: _GaussianActionModel, inputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    return -model(inputs).log_prob(targets).sum(-1).mean()


def action_predictability(
    actions: ArrayLike | torch.Tensor,
    horizons: Sequence[int] = (3, 5, 8, 10),
    hidden: int = 256,
    epochs: int = 50,
    batch_size: int = 1024,
    lr: float = 1e-3,
    holdout_fraction: float = 0.2,
    seed: int = 0,
    min_log_std: float = -5.0,
    max_log_std: float = 2.0,
) -> dict[int, float]:
    """Held-out negative log-likelihood of ``k``-step-ahead action prediction.

    For each horizon ``k`` a fresh model ``q_k(a_{t+k} | a_t) = N(mu(a_t), diag(sigma(a_t)^2))``
    (MLP ``A -> hidden -> hidden -> 2A`` with ReLU; ``log sigma`` squashed into
    ``[min_log_std, max_log_std]`` by a scaled ``tanh``) is trained with Adam to minimise

    ``NLL_k = -1/|D| sum_{(a_t, a_{t+k}) in D} sum_i log q_k(a_{t+k, i} | a_t)``

    over all pairs of the training trajectories, for ``epochs`` passes in shuffled
    minibatches of ``batch_size`` pairs. The reported value is ``NLL_k`` (in nats, summed
    over action dimensions, averaged over pairs) on the held-out trajectories. The split
    is by trajectory, not by step, so that no held-out pair shares a trajectory with a
    training pair. Actions are used as given (in ``[-1, 1]`` for the paper's tasks).

    Everything random (split, initialisation, shuffling) is drawn from ``seed``; the
    caller's global torch random state is left unchanged.

    Args:
        actions: ``[N_traj, T, act_dim]`` actions of the policy, NumPy array or tensor.
            Computation runs on the tensor's device (CPU for arrays).
        horizons: the ``k`` values, each in ``[1, T)``.
        hidden: width of the two hidden layers.
        epochs: number of passes over the training pairs.
        batch_size: number of pairs per Adam step.
        lr: Adam learning rate.
        holdout_fraction: fraction of trajectories held out, in ``(0, 1)``; at least one
            trajectory is held out and at least one is trained on.
        seed: seed of the split, the initialisation and the minibatch order.
        min_log_std: lower bound of the predicted log standard deviation.
        max_log_std: upper bound of the predicted log standard deviation.

    Returns:
        ``{k: held-out NLL}`` for every horizon.

    Examples:
        >>> import torch
        >>> t = torch.arange(100.0)
        >>> phase = torch.rand(10, 1) * 6.28
        >>> actions = torch.stack([torch.sin(0.3 * t + phase), torch.cos(0.3 * t + phase)], -1)
        >>> nll = action_predictability(actions, horizons=(3, 5), hidden=32, epochs=20)
        >>> sorted(nll)
        [3, 5]
    """
    actions = _as_actions(actions)
    num_holdout = _check_split(actions, horizons, holdout_fraction, hidden, epochs, batch_size)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        order = torch.randperm(actions.shape[0]).to(actions.device)
        held_out, train = actions[order[:num_holdout]], actions[order[num_holdout:]]
        result = {}
        for horizon in horizons:
            inputs, targets = _pairs(train, horizon)
            model = _GaussianActionModel(actions.shape[-1], hidden, min_log_std, max_log_std).to(actions.device)
            optimizer = torch.optim.Adam(model.parameters(), lr=lr)
            for _ in range(epochs):
                for batch in torch.randperm(inputs.shape[0]).to(actions.device).split(batch_size):
                    loss = _nll(model, inputs[batch], targets[batch])
                    optimizer.zero_grad()
                    loss.backward()
                    optimizer.step()
            with torch.no_grad():
                result[int(horizon)] = _nll(model, *_pairs(held_out, horizon)).item()
    return result


def _as_actions(actions: ArrayLike | torch.Tensor) -> torch.Tensor:
    """``actions`` as a float32 ``[N_traj, T, act_dim]`` tensor (detached, on its device)."""
    if isinstance(actions, torch.Tensor):
        actions = actions.detach().float()
    else:
        actions = torch.as_tensor(np.asarray(actions), dtype=torch.float32)
    if actions.ndim != 3:
        raise ValueError(
            f"actions has shape {tuple(actions.shape)}: expected [N_traj, T, act_dim]."
        )
    if actions.shape[1] == 0 or actions.shape[2] == 0:
        raise ValueError(f"empty trajectory: actions has shape {tuple(actions.shape)}.")
    return actions


def _check_split(
    actions: torch.Tensor,
    horizons: Sequence[int],
    holdout_fraction: float,
    hidden: int,
    epochs: int,
    batch_size: int,
) -> int:
    """Checks the settings of :func:`action_predictability`; the number of held-out trajectories."""
    num_trajectories, num_steps, _ = actions.shape
    if not horizons:
        raise ValueError("horizons is empty: expected at least one horizon.")
    for horizon in horizons:
        if horizon <= 0:
            raise ValueError(f"horizon {horizon} must be positive.")
        if horizon >= num_steps:
            raise ValueError(
                f"horizon {horizon} must be smaller than the trajectory length T={num_steps}."
            )
    if not 0.0 < holdout_fraction < 1.0:
        raise ValueError(f"holdout_fraction must be in (0, 1), got {holdout_fraction}.")
    num_holdout = max(1, round(holdout_fraction * num_trajectories))
    if num_holdout >= num_trajectories:
        raise ValueError(
            f"need at least one training trajectory: {num_trajectories} trajectories with "
            f"holdout_fraction={holdout_fraction} leave none to train on."
        )
    if hidden <= 0 or epochs <= 0 or batch_size <= 0:
        raise ValueError(
            f"hidden, epochs and batch_size must be positive, got {hidden}, {epochs}, {batch_size}."
        )
    return num_holdout
