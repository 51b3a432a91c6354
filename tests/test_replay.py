import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.envs import CatTensors, DMControlEnv, DoubleToFloat, StepCounter, TransformedEnv  # noqa: E402

from torchrl_mtc.data import as_slices, make_slice_replay_buffer  # noqa: E402
from torchrl_mtc.modules import make_mtc_networks  # noqa: E402
from torchrl_mtc.objectives import make_loss  # noqa: E402

HISTORY = 4


@pytest.fixture(scope="module")
def collected():
    """400 finger_spin transitions from a random policy, in episodes truncated at 50 steps."""
    env = TransformedEnv(
        DMControlEnv("finger", "spin"),
        CatTensors(in_keys=["position", "velocity", "touch"], out_key="observation"),
    )
    env.append_transform(DoubleToFloat())
    env.append_transform(StepCounter(max_steps=50))
    env.set_seed(0)
    collector = Collector(env, None, frames_per_batch=200, total_frames=400)
    data = torch.cat([batch.reshape(-1) for batch in collector])
    collector.shutdown()
    return env, data


def test_samples_are_batch_by_history_and_never_cross_episodes(collected):
    _, data = collected
    buffer = make_slice_replay_buffer(1000, HISTORY, num_slices=64)
    buffer.extend(data)
    torch.manual_seed(0)
    batch = buffer.sample()
    assert batch.shape == (64, HISTORY)
    mask = batch["collector", "mask"]
    traj = batch["collector", "traj_ids"]
    assert (traj == traj[:, :1]).all()
    steps = batch["step_count"].squeeze(-1)
    real_steps = torch.where(mask, steps, steps[:, :1] + torch.arange(HISTORY))
    assert (real_steps.diff(dim=1) == 1).all()


def test_every_step_of_an_episode_is_trained_including_the_first(collected):
    _, data = collected
    buffer = make_slice_replay_buffer(1000, HISTORY, num_slices=256)
    buffer.extend(data)
    torch.manual_seed(0)
    trained = []
    for _ in range(10):
        batch = buffer.sample()
        last = batch["collector", "mask"].sum(-1) - 1
        trained.append(batch["step_count"][torch.arange(256), last].squeeze(-1))
    trained = torch.cat(trained)
    # step_count counts from 0 at reset: the first transition of an episode has step_count 0
    assert set(trained.tolist()) == set(range(50))
    short = (batch["collector", "mask"].sum(-1) < HISTORY).float().mean()
    assert 0 < short < 0.25  # short histories happen, at episode starts only


def test_loss_trains_on_sampled_slices_from_a_real_env(collected):
    env, data = collected
    buffer = make_slice_replay_buffer(1000, HISTORY, num_slices=32)
    buffer.extend(data)
    networks = make_mtc_networks(
        env.observation_spec["observation"].shape[-1],
        env.action_spec,
        actor_hidden=(32, 32),
        critic_hidden=(32, 32),
    )
    loss = make_loss("mtc", networks, history_length=HISTORY)
    out = loss(buffer.sample())
    total = sum(out[key] for key in loss.loss_keys)
    total.backward()
    assert torch.isfinite(total)


def test_memmap_storage_on_disk(tmp_path, collected):
    _, data = collected
    buffer = make_slice_replay_buffer(1000, HISTORY, num_slices=8, scratch_dir=tmp_path)
    buffer.extend(data)
    assert buffer.sample().shape == (8, HISTORY)
    assert any(tmp_path.rglob("*.memmap"))


def test_as_slices_views_flat_batches():
    flat = TensorDict({"x": torch.arange(12)}, [12])
    assert as_slices(flat, 4)["x"].tolist() == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    with pytest.raises(ValueError, match="12 items is not a whole number of slices of history_length=5"):
        as_slices(flat, 5)
    with pytest.raises(ValueError, match=r"batch_size=\[3, 4\]"):
        as_slices(flat.reshape(3, 4), 4)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(capacity=0, history_length=4, num_slices=2), "capacity must be a positive integer, got 0"),
        (dict(capacity=10, history_length=0, num_slices=2), "history_length must be a positive integer, got 0"),
        (dict(capacity=10, history_length=4, num_slices=-1), "num_slices must be a positive integer, got -1"),
        (dict(capacity=3, history_length=4, num_slices=2), "history_length=4 cannot exceed the buffer capacity=3"),
    ],
)
def test_bad_buffer_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_slice_replay_buffer(**kwargs)
