"""Image augmentation of sampled replay batches: random shifts (DrQ, CURL, the paper's pixel MTC)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs import Transform

from torchrl_mtc._validation import check_positive_int


def shift_images(images: torch.Tensor, shifts: torch.Tensor) -> torch.Tensor:
    """Translates images by integer offsets with replicate padding.

    ``out[..., c, i, j] = images[..., c, clamp(i + dy), clamp(j + dx)]`` where ``(dy, dx) =
    shifts[...]`` and the clamp to the image replicates its border: the same as padding with
    ``mode="replicate"`` and cropping at offset ``(pad + dy, pad + dx)``. Any dtype (uint8
    stays uint8); one gather, no loop over images.

    Args:
        images: ``[*batch, C, H, W]``.
        shifts: integer ``[*b, 2]`` offsets (dy, dx), ``b`` broadcastable to ``batch``.

    Examples:
        >>> import torch
        >>> image = torch.arange(16).reshape(1, 1, 4, 4)
        >>> shift_images(image, torch.tensor([[1, 0]]))[0, 0]
        tensor([[ 4,  5,  6,  7],
                [ 8,  9, 10, 11],
                [12, 13, 14, 15],
                [12, 13, 14, 15]])
    """
    *batch_shape, channels, height, width = images.shape
    shifts = shifts.to(device=images.device, dtype=torch.long).expand(*batch_shape, 2)
    rows = (torch.arange(height, device=images.device) + shifts[..., :1]).clamp_(0, height - 1)
    cols = (torch.arange(width, device=images.device) + shifts[..., 1:]).clamp_(0, width - 1)
    index = (rows.unsqueeze(-1) * width + cols.unsqueeze(-2)).flatten(-2).unsqueeze(-2)
    flat = images.flatten(-2)
    return flat.gather(-1, index.expand(flat.shape)).view(images.shape)


def _random_shifts(
    shape: Sequence[int], pad: int, device: torch.device, generator: torch.Generator | None
) -> torch.Tensor:
    return torch.randint(-pad, pad + 1, (*shape, 2), device=device, generator=generator)


class RandomShift(nn.Module):
    """Random shift augmentation (DrQ, CURL): each image moves by up to ``pad`` pixels.

    Equivalent to padding every image with ``pad`` replicated border pixels and cropping it back
    at a uniform random offset; the offsets of different images are independent.

    Args:
        pad: the largest shift, in pixels (the paper: 4).
        generator: optional ``torch.Generator`` for reproducible shifts.

    Examples:
        >>> import torch
        >>> images = torch.randint(0, 256, (8, 9, 84, 84), dtype=torch.uint8)
        >>> out = RandomShift(4)(images)
        >>> out.shape, out.dtype
        (torch.Size([8, 9, 84, 84]), torch.uint8)
    """

    def __init__(self, pad: int = 4, generator: torch.Generator | None = None) -> None:
        super().__init__()
        check_positive_int("pad", pad)
        self.pad = pad
        self.generator = generator

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        shifts = _random_shifts(images.shape[:-3], self.pad, images.device, self.generator)
        return shift_images(images, shifts)


class RandomShiftTransform(Transform):
    """Replay-buffer transform: random shifts of sampled ``[B, H]`` pixel slices.

    One shift is drawn per slice (first batch dim) and applied to all its H steps and to every
    key in ``in_keys``. Sharing the shift
    along the slice keeps the history consistent: ``("next", "pixels")[k]`` still equals
    ``pixels[k + 1]``, and MTC's LSTM predictors see one coherent trajectory (as if filmed by a
    slightly displaced camera) rather than latents that jump with a fresh translation at every
    step, which they could not predict. Slices differ from each other, which is what the
    augmentation needs.

    Args:
        pad: the largest shift, in pixels.
        in_keys: the image entries to shift, ``[*batch, C, H, W]``: the observation and the next
            observation, e.g. ``["pixels", ("next", "pixels")]``.
        generator: optional ``torch.Generator`` for reproducible shifts.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> shift = RandomShiftTransform(4, ["pixels", ("next", "pixels")])
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10), transform=shift, batch_size=2)
        >>> pixels = torch.randint(0, 256, (10, 9, 84, 84), dtype=torch.uint8)
        >>> _ = rb.extend(TensorDict({"pixels": pixels, "next": {"pixels": pixels}}, [10]))
        >>> rb.sample()["pixels"].shape
        torch.Size([2, 9, 84, 84])
    """

    def __init__(
        self,
        pad: int,
        in_keys: Sequence[NestedKey],
        generator: torch.Generator | None = None,
    ) -> None:
        check_positive_int("pad", pad)
        super().__init__(in_keys=list(in_keys), out_keys=list(in_keys))
        self.pad = pad
        self.generator = generator

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.batch_dims < 1:
            raise ValueError(
                "RandomShiftTransform needs a batch dimension to draw one shift per slice."
            )
        slices = tensordict.batch_size[0]
        device = tensordict.get(self.in_keys[0]).device
        shifts = _random_shifts((slices,), self.pad, device, self.generator)
        shifts = shifts.view(slices, *([1] * (tensordict.batch_dims - 1)), 2)
        for key in self.in_keys:
            tensordict.set(key, shift_images(tensordict.get(key), shifts))
        return tensordict
