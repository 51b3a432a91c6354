"""``MTCLoss`` on TorchRL's own ``SliceSampler``: the layouts that work, and the rows refused.

The storage holds consecutive episodes of known, varied lengths (some shorter than a slice),
as a TorchRL collector writes them: ``("collector", "traj_ids")`` per episode, ``("next",
"done")`` at each episode's last step, ``"step_count"`` its step within the episode.
"""

from __future__ import annotations

import doctest
import re
import warnings
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, LazyTensorStorage, SliceSampler, TensorDictReplayBuffer

import torchrl_mtc.data.replay
from tests._factories import ACTION_DIM, OBS_DIM, slice_batch, small_loss
from torchrl_mtc import as_slices
from torchrl_mtc.modules import make_critic, make_policy
from torchrl_mtc.objectives.lz_sac import LZSACLoss

T = 4  # small_loss(): history_length=4, trained_positions=1
SLICES = 16
TRAJ = ("collector", "traj_ids")
MASK = ("collector", "mask")
# Six of ten episodes are shorter than a slice.
LENGTHS = [2, 3, 7, 1, 5, 12, 3, 9, 2, 3]
LONG_LENGTHS = [5, 9, 6, 12, 4]

LAYOUTS = {
    "strict_length=True + as_slices": {"strict_length": True},
    "pad_output=True + as_slices": {"strict_length": False, "pad_output": True},
    "output_layout='batch_time'": {"strict_length": False, "output_layout": "batch_time"},
}


def episodes(lengths: list[int], seed: int = 0) -> TensorDict:
    """The flat transitions of consecutive episodes of ``lengths``, ids 10, 11, ..."""
    generator = torch.Generator().manual_seed(seed)
    parts = []
    for episode, length in enumerate(lengths):
        observations = torch.randn(length + 1, OBS_DIM, generator=generator)
        last = torch.arange(length) == length - 1
        parts.append(
            TensorDict(
                {
                    "observation": observations[:-1],
                    "action": torch.rand(length, ACTION_DIM, generator=generator) * 2 - 1,
                    "step_count": torch.arange(length),
                    "next": {
                        "observation": observations[1:],
                        "reward": torch.randn(length, 1, generator=generator),
                        "done": last.unsqueeze(-1),
                        "terminated": last.unsqueeze(-1),
                    },
                    "collector": {"traj_ids": torch.full((length,), 10 + episode)},
                },
                [length],
            )
        )
    return torch.cat(parts)


def torchrl_buffer(data: TensorDict, **sampler_kwargs) -> TensorDictReplayBuffer:
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(len(data)),
        sampler=SliceSampler(slice_len=T, traj_key=TRAJ, **sampler_kwargs),
        batch_size=SLICES * T,
    )
    buffer.extend(data)
    return buffer


def sample_slices(buffer: TensorDictReplayBuffer) -> TensorDictBase:
    batch = buffer.sample()
    return batch if batch.batch_dims == 2 else as_slices(batch, T)


def real_histories(batch: TensorDictBase) -> bool:
    """Whether every row's real steps are consecutive steps of one episode."""
    mask = batch.get(MASK, torch.ones(batch.batch_size, dtype=torch.bool))
    for ids, steps, real in zip(batch[TRAJ], batch["step_count"], mask, strict=True):
        ids, steps = ids[real], steps[real]
        if (ids != ids[0]).any() or (steps.diff() != 1).any():
            return False
    return True


def trained_steps(batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``step_count`` of the step each row trains (its last real one) and its episode's length."""
    mask = batch.get(MASK, torch.ones(batch.batch_size, dtype=torch.bool))
    last = mask.sum(-1) - 1
    rows = torch.arange(batch.shape[0])
    episode = batch[TRAJ][rows, last] - 10
    return batch["step_count"][rows, last], torch.tensor(LENGTHS)[episode]


@pytest.mark.parametrize("layout", LAYOUTS)
def test_each_working_layout_trains_mtc_loss_on_real_histories(layout):
    buffer = torchrl_buffer(episodes(LENGTHS), **LAYOUTS[layout])
    loss = small_loss()
    torch.manual_seed(0)
    batch = sample_slices(buffer)
    assert batch.shape == (SLICES, loss.slice_length)
    assert real_histories(batch)
    out = loss(batch)
    sum(out[key] for key in loss.loss_keys).backward()
    assert all(torch.isfinite(out[key]) for key in loss.loss_keys)
    assert loss.trained_mask(batch).all()

    step, length = trained_steps(batch)
    if layout.startswith("strict"):
        # Full slices only: no episode shorter than T, no step before T - 1 is ever trained.
        assert (length >= T).all() and (step >= T - 1).all()
    else:
        # A short episode is one whole padded slice: only its last step is trained.
        short = length < T
        assert short.any()
        assert (step[short] == length[short] - 1).all()
        assert (step[~short] >= T - 1).all()


def test_ragged_flat_batches_are_refused_whenever_a_row_crosses_episodes():
    buffer = torchrl_buffer(episodes(LENGTHS), strict_length=False)
    loss = small_loss()
    whole = crossing = 0
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "SliceSampler returned a short flat batch")
        for seed in range(40):
            torch.manual_seed(seed)
            flat = buffer.sample()
            assert len(flat) < SLICES * T  # some slices are short
            if len(flat) % T:
                with pytest.raises(ValueError, match="is not a whole number of slices.*pad_output"):
                    as_slices(flat, T)
                continue
            whole += 1
            rows = flat.reshape(-1, T)
            assert not real_histories(rows)
            with pytest.raises(
                ValueError,
                match=r"row \d+ of the \[\d+, 4\] batch of slices (mixes two trajectories|goes on "
                r"past the end of a slice).*output_layout='batch_time'",
            ):
                as_slices(flat, T)
            # The loss itself refuses the rows whose trajectory id changes, reshaped by hand.
            if (rows[TRAJ].diff(dim=-1) != 0).any():
                crossing += 1
                with pytest.raises(ValueError, match="mixes two trajectories"):
                    loss(rows)
    assert whole >= 3 and crossing >= 3  # the sizes that divide by T were met, and refused


def test_ragged_flat_batches_are_accepted_when_no_row_crosses():
    buffer = torchrl_buffer(episodes(LONG_LENGTHS), strict_length=False)
    loss = small_loss()
    for seed in range(5):
        torch.manual_seed(seed)
        batch = as_slices(buffer.sample(), T)
        assert batch.shape == (SLICES, T) and real_histories(batch)
        assert torch.isfinite(loss(batch)["loss_qvalue"])


def test_as_slices_refuses_two_slices_of_one_episode_in_a_row():
    # Slices [0, 1, 2] and [1, 2, 3] of one episode viewed as 2-step rows: the ids never change,
    # but row 1 joins step 2 to step 1. The sampler's ("next", "done") at each slice end says so.
    episode = episodes([5])
    flat = torch.cat([episode[0:3], episode[1:4]])
    flat["next", "done"][[2, 5]] = True
    with pytest.raises(
        ValueError,
        match=r"row 1 of the \[3, 2\] batch of slices goes on past the end of a slice or episode: "
        r"\('next', 'done'\) is set at step 0 and step 1 is real",
    ):
        as_slices(flat, 2)
    assert as_slices(flat, 2, done_key=None).shape == (3, 2)
    assert as_slices(flat, 3)["step_count"].tolist() == [[0, 1, 2], [1, 2, 3]]


def test_mtc_loss_refuses_a_row_whose_trajectory_id_changes_at_a_real_step():
    loss = small_loss()
    batch = slice_batch(batch=6, steps=T)
    batch[TRAJ] = torch.arange(6)[:, None].expand(6, T).clone()
    torch.manual_seed(0)
    expected = loss(batch.exclude(TRAJ))
    torch.manual_seed(0)
    checked = loss(batch)
    for key in loss.out_keys:
        assert torch.equal(checked[key], expected[key]), key

    batch[TRAJ][3, 2:] = 8
    with pytest.raises(
        ValueError,
        match=r"row 3 of the \[6, 4\] batch of slices mixes two trajectories: \('collector', "
        r"'traj_ids'\) goes from 3 to 8 at step 2, a real step",
    ):
        loss(batch)
    with pytest.raises(ValueError, match="row 3"):
        loss.trained_mask(batch)
    # Steps marked as padding may hold anything.
    batch[MASK] = torch.arange(T) < torch.tensor([4, 4, 4, 2, 4, 4])[:, None]
    assert loss.trained_mask(batch).all()
    # Without trajectory ids there is nothing to check.
    assert torch.isfinite(loss(batch.exclude(TRAJ))["loss_qvalue"])


def test_the_trajectory_key_follows_set_keys():
    loss = small_loss()
    loss.set_keys(traj_ids="episode")
    batch = slice_batch(batch=4, steps=T)
    batch["episode"] = torch.tensor([[0, 0, 0, 0], [1, 1, 1, 1], [2, 2, 5, 5], [3, 3, 3, 3]])
    batch[TRAJ] = batch["episode"].clone()
    with pytest.raises(ValueError, match=r"row 2 .* 'episode' goes from 2 to 5 at step 2"):
        loss(batch)
    # The default key is no longer read.
    assert torch.isfinite(loss(batch.exclude("episode"))["loss_qvalue"])


def test_sequence_prior_losses_refuse_rows_that_cross_episodes():
    actor = make_policy(
        OBS_DIM, Bounded(-1.0, 1.0, shape=(ACTION_DIM,)), (16,), z_key="observation"
    )
    loss = LZSACLoss(actor, make_critic(OBS_DIM, ACTION_DIM, (16,)), history_length=T)
    loss.make_value_estimator(gamma=0.9)
    buffer = torchrl_buffer(episodes(LENGTHS), strict_length=False, pad_output=True)
    torch.manual_seed(0)
    batch = as_slices(buffer.sample(), T)
    assert torch.isfinite(loss(batch)["loss_qvalue"])
    batch[TRAJ][0, -1] += 100
    batch[MASK][0] = True
    with pytest.raises(ValueError, match="row 0 .* mixes two trajectories"):
        loss(batch)


def test_check_slice_rows_names_a_bad_trajectory_id_shape():
    batch = TensorDict({"collector": {"traj_ids": torch.zeros(3, 4, 2)}}, [3, 4])
    with pytest.raises(ValueError, match=r"one trajectory id per step; got shape \[3, 4, 2\]"):
        torchrl_mtc.data.replay.check_slice_rows(batch)


def test_replay_docstring_examples_run():
    result = doctest.testmod(torchrl_mtc.data.replay, optionflags=doctest.ELLIPSIS)
    assert result.attempted and not result.failed


def test_the_replay_doc_slice_sampler_example_runs():
    text = (Path(__file__).resolve().parents[1] / "docs" / "replay.md").read_text()
    section = text.split("## TorchRL's `SliceSampler`", 1)[1].split("\n## ", 1)[0]
    example = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    namespace: dict = {"__name__": "replay_doc"}
    exec(compile(example, "docs/replay.md", "exec"), namespace)
    out, slices = namespace["out"], namespace["slices"]
    assert slices.shape == (32, 8) and torch.isfinite(out["loss_qvalue"])
    stored = set(namespace["batch_time"][:].keys(True, True))
    assert {"observation", "action", ("next", "observation"), ("collector", "traj_ids")} <= stored
    assert not stored & {"z", "z_loc", "z_scale", "loc", "scale", "action_log_prob"}
