"""The collected entries a loss never reads, to keep out of a replay buffer."""

from __future__ import annotations

from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.objectives import LossModule


def unread_policy_entries(policy: TensorDictModuleBase, loss: LossModule) -> list[NestedKey]:
    """The entries ``policy`` reads or writes in a collected batch that ``loss`` never reads.

    A collection actor writes its intermediate results beside the action: MTC's actor its latent
    (``z``, ``z_loc``, ``z_scale``), the Gaussian's ``loc`` and ``scale`` and the
    ``action_log_prob``, about 100 floats per walker transition beside a 24-float observation.
    A history policy reads, root and ``"next"``, the observations the env stacks for it, which
    ``MTCLoss`` rebuilds from the replay's slices. The losses recompute all of these from the
    stored observations and actions, so a replay that leaves them out trains exactly the same
    (the keys ``loss.in_keys`` names are kept, whoever writes them).

    Keep them out of a TorchRL replay buffer when writing, with TorchRL's own transform:

        >>> from torchrl.envs import ExcludeTransform
        >>> rb.append_transform(ExcludeTransform(*unread_policy_entries(actor, loss), inverse=True))

    (``inverse=True``: excluded on ``extend``, the path a buffer's inverse transforms take.) A
    :class:`~torchrl_mtc.data.HistoryReplayBuffer` with such a transform also drops them from an
    older dump it loads.
    """
    read = {unravel_key(key) for key in loss.in_keys}
    entries: list[NestedKey] = []
    for key in policy.in_keys:
        entries += [k for k in (unravel_key(key), unravel_key(("next", key))) if k not in read]
    entries += [unravel_key(key) for key in policy.out_keys if unravel_key(key) not in read]
    return list(dict.fromkeys(entries))
