import os

os.environ.setdefault("MUJOCO_GL", "egl")

import inspect  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pickle  # noqa: E402
import warnings  # noqa: E402
from functools import partial  # noqa: E402

import pytest  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.data import LazyMemmapStorage, TensorDictReplayBuffer  # noqa: E402
from torchrl.envs import (  # noqa: E402
    CatTensors,
    DMControlEnv,
    DoubleToFloat,
    SerialEnv,
    StepCounter,
    TransformedEnv,
)

from tests.test_pixels import _filled, rollout  # noqa: E402, F401 (a fixture)
from torchrl_mtc.data import (  # noqa: E402
    DumpFormatError,
    FramePool,
    HistoryReplayBuffer,
    HistorySliceSampler,
    as_slices,
    make_history_replay_buffer,
    make_pixel_slice_replay_buffer,
    make_slice_replay_buffer,
)
from torchrl_mtc.data.safe_dump import load_state, save_state  # noqa: E402
from torchrl_mtc.envs import make_env  # noqa: E402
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


def collector_batches(episode_lengths, frames_per_env, batches):
    """``[N, T]`` batches as a collector over N envs writes them, flattened env-major.

    Env ``i`` plays episodes of the lengths ``episode_lengths[i]``, in a cycle; trajectory ids
    are numbered in the order the episodes start (env ``i`` starts with id ``i``). Each
    transition has its step ``t`` within its episode and the episode's ``length``.
    """
    envs = len(episode_lengths)
    traj = list(range(envs))
    step = [0] * envs
    episode = [0] * envs
    next_traj = envs
    out = []
    for _ in range(batches):
        columns = {
            name: torch.zeros(envs, frames_per_env, dtype=torch.long)
            for name in ("t", "length", "traj")
        }
        done = torch.zeros(envs, frames_per_env, 1, dtype=torch.bool)
        for time in range(frames_per_env):
            for env in range(envs):
                length = episode_lengths[env][episode[env] % len(episode_lengths[env])]
                columns["t"][env, time], columns["length"][env, time] = step[env], length
                columns["traj"][env, time] = traj[env]
                step[env] += 1
                if step[env] == length:
                    done[env, time] = True
                    step[env], episode[env] = 0, episode[env] + 1
                    traj[env], next_traj = next_traj, next_traj + 1
        batch = TensorDict(
            {
                "t": columns["t"],
                "length": columns["length"],
                "next": {"done": done},
                "collector": {"traj_ids": columns["traj"]},
            },
            [envs, frames_per_env],
        )
        out.append(batch.reshape(-1))
    return out


def assert_whole_histories(batch, buffer, slice_len, step_key="t"):
    """Each row: consecutive steps of one trajectory, as long as the stored steps allow."""
    stored = buffer.storage[:]
    held = set(
        zip(
            stored["collector", "traj_ids"].tolist(),
            stored[step_key].reshape(-1).tolist(),
            strict=True,
        )
    )
    assert len(held) == len(buffer)
    mask = batch["collector", "mask"]
    lengths = mask.sum(-1)
    steps = batch[step_key].reshape(mask.shape)
    trajectories = batch["collector", "traj_ids"]
    for row, n in enumerate(lengths.tolist()):
        assert n >= 1 and mask[row, :n].all() and not mask[row, n:].any()
        traj, t = trajectories[row, :n], steps[row, :n]
        assert (traj == traj[-1]).all()
        assert (t.diff() == 1).all()
        first = int(t[0])
        assert n == slice_len or first == 0 or (int(traj[0]), first - 1) not in held
        # right padding repeats the last real step
        assert (batch["index"][row, n:] == batch["index"][row, n - 1]).all()


def test_samples_are_batch_by_history_and_never_cross_episodes(collected):
    _, data = collected
    buffer = make_slice_replay_buffer(1000, HISTORY, num_slices=64)
    buffer.extend(data)
    torch.manual_seed(0)
    batch = buffer.sample()
    assert batch.shape == (64, HISTORY)
    assert batch.names == [None, "time"]
    assert_whole_histories(batch, buffer, HISTORY, step_key="step_count")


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


def test_slice_ends_are_uniform_over_stored_transitions():
    """Chi-square test of the trained (last real) step's slot; episodes of 1-40 steps, wrapped."""
    capacity, slice_len, num_slices = 120, 5, 512
    buffer = make_slice_replay_buffer(capacity, slice_len, num_slices)
    for batch in collector_batches([[1, 40, 3], [7, 2], [25, 1, 1, 9]], 10, 7):
        buffer.extend(batch)
    assert len(buffer) == capacity
    torch.manual_seed(0)
    counts = torch.zeros(capacity)
    draws = 60
    for _ in range(draws):
        batch = buffer.sample()
        last = batch["collector", "mask"].sum(-1) - 1
        ends = batch["index"][torch.arange(num_slices), last]
        counts += torch.bincount(ends, minlength=capacity)
    expected = draws * num_slices / capacity
    chi_square = float(((counts - expected) ** 2 / expected).sum())
    dof = capacity - 1
    # the 1e-6 upper tail of chi-square(dof) lies below dof + 6 * sqrt(2 dof) for dof ~ 100
    assert chi_square < dof + 6 * math.sqrt(2 * dof), chi_square
    # short episodes are not favoured: their steps are trained as often as the others
    short_episode = buffer.storage[:]["length"] <= 3
    assert short_episode.sum() >= 10
    assert counts[short_episode].mean() == pytest.approx(expected, rel=0.1)


@pytest.mark.parametrize("extends_per_sample", [1, 4], ids=["each-extend", "overwritten-unsampled"])
def test_interleaved_trajectories_through_ring_overwrite(extends_per_sample):
    """Three envs' trajectories, interleaved env-major, in a ring that wraps many times.

    With four extends (120 transitions) between samples, a 64-slot ring overwrites transitions
    before the sampler ever links them.
    """
    slice_len = 6
    buffer = make_slice_replay_buffer(64, slice_len, num_slices=128)
    torch.manual_seed(0)
    batches = collector_batches([[5, 2, 9], [13], [1, 4, 30]], 10, 24)
    for number, batch in enumerate(batches, 1):
        buffer.extend(batch)
        if number % extends_per_sample == 0:
            assert_whole_histories(buffer.sample(), buffer, slice_len)


def test_single_transitions_added_one_by_one():
    buffer = make_slice_replay_buffer(20, 3, num_slices=32)
    for transition in torch.cat(collector_batches([[4], [6]], 5, 3)).unbind(0):
        buffer.add(transition)
    torch.manual_seed(0)
    assert_whole_histories(buffer.sample(), buffer, 3)


def test_a_done_step_ends_a_trajectory_whose_id_goes_on():
    """Episodes of 5 steps under one trajectory id, split across extends before and after a done."""
    t = torch.arange(30) % 5
    data = TensorDict(
        {
            "t": t,
            "next": {"done": (t == 4)[:, None]},
            "collector": {"traj_ids": torch.zeros(30, dtype=torch.long)},
        },
        [30],
    )
    buffer = make_slice_replay_buffer(100, 4, num_slices=256)
    torch.manual_seed(0)
    for start, stop in ((0, 10), (10, 22), (22, 30)):
        buffer.extend(data[start:stop])
        batch = buffer.sample()  # links each extend on its own
    lengths = batch["collector", "mask"].sum(-1)
    rows = torch.arange(256)
    assert torch.equal(lengths, (batch["t"][rows, lengths - 1] + 1).clamp(max=4))
    first = batch["t"][rows, 0]
    assert torch.equal(
        batch["t"], (first[:, None] + torch.arange(4)).minimum(batch["t"][rows, lengths - 1, None])
    )


def test_multi_env_collector_keeps_every_episode_whole():
    """A SerialEnv of 3 finger_spin envs with episodes of 5, 8 and 13 steps, [3, 10] batches."""
    lengths = (5, 8, 13)
    env = SerialEnv(
        3,
        [
            partial(make_env, "dmc", "spin", seed=i, domain="finger", episode_length=length)
            for i, length in enumerate(lengths)
        ],
    )
    collector = Collector(env, None, frames_per_batch=3 * 10, total_frames=3 * 10 * 6)
    slice_len = 8
    buffer = make_slice_replay_buffer(1000, slice_len, num_slices=256)
    for batch in collector:
        buffer.extend(batch.reshape(-1))
    collector.shutdown()
    torch.manual_seed(0)
    batch = buffer.sample()
    assert_whole_histories(batch, buffer, slice_len, step_key="step_count")
    lengths_seen = batch["collector", "mask"].sum(-1)
    last_step = batch["step_count"].squeeze(-1)[torch.arange(256), lengths_seen - 1]
    assert torch.equal(lengths_seen, (last_step + 1).clamp(max=slice_len))
    assert set(last_step.tolist()) == set(range(13))


def test_trained_positions_lengthen_the_slices(collected):
    env, data = collected
    buffer = make_history_replay_buffer(1000, HISTORY, num_slices=16, trained_positions=3)
    buffer.extend(data)
    networks = make_mtc_networks(env.observation_spec["observation"].shape[-1], env.action_spec)
    loss = make_loss("mtc", networks, history_length=HISTORY, trained_positions=3)
    assert buffer.sample().shape == (16, HISTORY + 2) == (16, loss.slice_length)
    # TorchRL's batch_size counts the steps sampled, not the 16 * 3 transitions trained
    assert buffer.batch_size == 16 * loss.slice_length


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


def test_sampler_inside_a_plain_torchrl_buffer(tmp_path):
    """HistorySliceSampler in TorchRL's own buffer, with a memmap storage."""
    storage = LazyMemmapStorage(50, scratch_dir=tmp_path)
    buffer = TensorDictReplayBuffer(storage=storage, sampler=HistorySliceSampler(4), batch_size=64)
    for batch in collector_batches([[3, 12], [7]], 10, 4):
        buffer.extend(batch)
    torch.manual_seed(0)
    assert_whole_histories(buffer.sample(), buffer, 4)


def test_prefetch_and_device_knobs(collected):
    _, data = collected
    buffer = make_history_replay_buffer(
        1000, HISTORY, 16, observation_key="observation", prefetch=2, device="cpu"
    )
    buffer.extend(data[:200])
    for start in range(200, 230, 10):
        batch = buffer.sample()
        buffer.extend(data[start : start + 10])
        assert batch.shape == (16, HISTORY)
        assert_whole_histories(batch, buffer, HISTORY, step_key="step_count")


def _filled_state_buffer(batches, capacity=64, **kwargs):
    buffer = make_slice_replay_buffer(capacity, 5, 32, **kwargs)
    for batch in batches:
        buffer.extend(batch)
    return buffer


@pytest.mark.parametrize("memmap", [False, True], ids=["ram", "memmap"])
def test_dump_and_load_restore_the_buffer(tmp_path, memmap):
    batches = collector_batches([[5, 2, 9], [13], [1, 4, 30]], 10, 9)
    scratch = (lambda name: tmp_path / name) if memmap else (lambda name: None)
    buffer = _filled_state_buffer(batches[:6], scratch_dir=scratch("a"))
    buffer.sample()
    buffer.extend(batches[6])  # dumped before the sampler links it
    buffer.dumps(tmp_path / "dump")
    assert not [p for p in (tmp_path / "dump").rglob("*") if p.suffix in (".pkl", ".pt", ".pickle")]
    restored = _filled_state_buffer([], scratch_dir=scratch("b"))
    restored.loads(tmp_path / "dump")
    assert len(restored) == len(buffer)
    for rb in (buffer, restored):  # trajectories continue across the dump
        rb.extend(batches[7])
        rb.extend(batches[8])
    for seed in range(3):
        torch.manual_seed(seed)
        expected = buffer.sample()
        torch.manual_seed(seed)
        assert (restored.sample() == expected).all()
    assert_whole_histories(restored.sample(), restored, 5)


def _tensor_shapes(dump):
    """``{path of a tensor in the dump's state: its shape}``, read from ``dump.json``."""
    shapes = {}

    def walk(node, path):
        if isinstance(node, dict) and "__tensor__" in node:
            shapes[path] = node["__tensor__"]["shape"]
        elif isinstance(node, dict):
            for key, value in node.items():
                walk(value, f"{path}.{key}" if path else key)
        elif isinstance(node, list):
            for position, value in enumerate(node):
                walk(value, f"{path}.{position}")

    walk(json.loads((dump / "dump.json").read_text())["state"], "")
    return shapes


def _as_old_dump(lean, old, capacity):
    """``lean`` rewritten as the code before lean dumps wrote it: the sampler's links at capacity."""
    state = load_state(lean)
    sampler = state["sampler"]
    filled = sampler["previous"].numel()
    sampler["previous"] = torch.cat([sampler["previous"], torch.arange(filled, capacity)])
    sampler["written_at"] = torch.cat([sampler["written_at"], torch.full((capacity - filled,), -1)])
    save_state(old, state)


def test_a_dump_holds_the_filled_slots_only_and_a_full_one_of_old_still_loads(tmp_path):
    capacity = 100_000
    batches = collector_batches([[5, 2, 9], [13], [1, 4, 30]], 10, 9)
    buffer = _filled_state_buffer(batches[:6], capacity=capacity)
    buffer.sample()
    buffer.extend(batches[6])  # dumped before the sampler links it
    buffer.dumps(tmp_path / "lean")
    stored = len(buffer)
    shapes = _tensor_shapes(tmp_path / "lean")
    linked = stored - batches[6].numel()  # the last batch waits for the next sample to be linked
    assert shapes["sampler.previous"] == shapes["sampler.written_at"] == [linked]
    assert all(not shape or shape[0] <= stored for shape in shapes.values()), shapes
    assert sum(p.stat().st_size for p in (tmp_path / "lean").rglob("*.bin")) < capacity  # bytes
    _as_old_dump(tmp_path / "lean", tmp_path / "old", capacity)

    restored = [_filled_state_buffer([], capacity=capacity) for _ in range(2)]
    restored[0].loads(tmp_path / "lean")
    restored[1].loads(tmp_path / "old")
    for rb in (buffer, *restored):
        rb.extend(batches[7])
        rb.extend(batches[8])
    _assert_same_samples(buffer, restored)


def _assert_same_samples(buffer, restored) -> None:
    """Each of ``restored`` samples what ``buffer`` samples, for three seeds."""
    for seed in range(3):
        torch.manual_seed(seed)
        expected = buffer.sample()
        for rb in restored:
            torch.manual_seed(seed)
            assert (rb.sample() == expected).all()


def test_a_pixel_dump_holds_the_written_frames_only_and_a_full_one_of_old_still_loads(rollout, tmp_path):  # noqa: F811
    def make():
        return make_pixel_slice_replay_buffer(40, 3, 8, frame_capacity=600, pixels_key="pixels")

    buffer = _filled(make(), rollout[:2])
    buffer.dumps(tmp_path / "lean")
    pool = next(t for t in buffer.transform if isinstance(t, FramePool))
    shapes = _tensor_shapes(tmp_path / "lean")
    (frames,) = [shape for path, shape in shapes.items() if path.endswith("frames")]
    (slot_ids,) = [shape for path, shape in shapes.items() if path.endswith("slot_ids")]
    assert frames[0] == slot_ids[0] == pool.frames_written < 600
    state = load_state(tmp_path / "lean")  # as the code before lean dumps wrote it: the whole pool
    (key,) = [key for key in state["transform"] if key.endswith("_extra_state")]
    extra = state["transform"][key]
    extra["frames"] = torch.cat([extra["frames"], extra["frames"].new_zeros(600 - frames[0], *frames[1:])])
    extra["slot_ids"] = torch.cat([extra["slot_ids"], torch.full((600 - frames[0],), -1)])
    save_state(tmp_path / "old", state)

    restored = [make(), make()]
    restored[0].loads(tmp_path / "lean")
    restored[1].loads(tmp_path / "old")
    for rb in (buffer, *restored):  # trajectories open in the pool go on after the dump
        rb.extend(rollout[2])
    _assert_same_samples(buffer, restored)


def test_loads_never_unpickles(tmp_path, monkeypatch):
    buffer = _filled_state_buffer(collector_batches([[5, 9], [13]], 10, 4))
    buffer.dumps(tmp_path)
    restored = _filled_state_buffer([])

    def refuse(*args, **kwargs):
        raise AssertionError("loads unpickled something")

    for name in ("load", "loads", "Unpickler"):
        monkeypatch.setattr(pickle, name, refuse)
    monkeypatch.setattr(torch, "load", refuse)
    restored.loads(tmp_path)
    monkeypatch.undo()
    torch.manual_seed(0)
    expected = buffer.sample()
    torch.manual_seed(0)
    assert (restored.sample() == expected).all()


def test_loads_checks_the_dump_before_loading(tmp_path):
    buffer = _filled_state_buffer(collector_batches([[5, 9], [13]], 10, 4))
    torchrl_dump = tmp_path / "torchrl"
    TensorDictReplayBuffer.dumps(buffer, torchrl_dump)  # TorchRL's format, with prefetch.pkl
    with pytest.raises(DumpFormatError, match="has no dump.json"):
        _filled_state_buffer([]).loads(torchrl_dump)

    dump = tmp_path / "ours"
    buffer.dumps(dump)
    with pytest.raises(ValueError, match="capacity=64; this buffer has capacity=100"):
        _filled_state_buffer([], capacity=100).loads(dump)
    index = (dump / "dump.json").read_text()
    (dump / "dump.json").write_text(index.replace('"dtype": "int64"', '"dtype": "object"', 1))
    with pytest.raises(DumpFormatError, match="dtype 'object' is not one of"):
        _filled_state_buffer([]).loads(dump)
    (dump / "dump.json").write_text(
        index.replace('"file": "tensors/000000.bin"', '"file": "../x.bin"')
    )
    with pytest.raises(DumpFormatError, match="is not a tensor file name"):
        _filled_state_buffer([]).loads(dump)
    (dump / "dump.json").write_text(index)
    tensor_file = dump / "tensors" / "000000.bin"
    tensor_file.write_bytes(tensor_file.read_bytes()[:-1])
    with pytest.raises(DumpFormatError, match="000000.bin holds"):
        _filled_state_buffer([]).loads(dump)


def test_as_slices_views_flat_batches():
    flat = TensorDict({"x": torch.arange(12)}, [12])
    assert as_slices(flat, 4)["x"].tolist() == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    with pytest.raises(
        ValueError, match="12 items is not a whole number of slices of slice_length=5"
    ):
        as_slices(flat, 5)
    with pytest.raises(ValueError, match=r"batch_size=\[3, 4\]"):
        as_slices(flat.reshape(3, 4), 4)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (
            dict(capacity=0, slice_length=4, num_slices=2),
            "capacity must be a positive integer, got 0",
        ),
        (
            dict(capacity=10, slice_length=0, num_slices=2),
            "slice_length must be a positive integer, got 0",
        ),
        (
            dict(capacity=10, slice_length=4, num_slices=-1),
            "num_slices must be a positive integer, got -1",
        ),
        (
            dict(capacity=3, slice_length=4, num_slices=2),
            "slices of slice_length=4 steps cannot exceed the buffer capacity=3",
        ),
        (
            dict(capacity=10, slice_length=4, num_slices=2, prefetch=-1),
            "prefetch must be a number of batches >= 0, got -1",
        ),
        (
            dict(capacity=10, slice_length=4, num_slices=2, pin_memory=True),
            "pin_memory=True stages batches for a CUDA device; got device=None",
        ),
        (
            dict(capacity=10, slice_length=4, num_slices=2, pin_memory=True, device="cpu"),
            "pin_memory=True stages batches for a CUDA device; got device='cpu'",
        ),
    ],
)
def test_bad_buffer_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_slice_replay_buffer(**kwargs)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(history_length=0), "history_length must be a positive integer, got 0"),
        (dict(history_length=4, trained_positions=0), "trained_positions must be a positive"),
        (dict(history_length=4, trained_positions=8), "slice_length=11 steps cannot exceed"),
    ],
)
def test_bad_history_buffer_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_history_replay_buffer(10, num_slices=2, **kwargs)


def test_sampler_errors_name_the_bad_value():
    with pytest.raises(ValueError, match="slice_len must be a positive integer, got 0"):
        HistorySliceSampler(0)
    buffer = HistoryReplayBuffer(storage=LazyMemmapStorage(10), sampler=HistorySliceSampler(4))
    with pytest.raises(RuntimeError, match="empty storage"):
        buffer.sample(8)
    buffer.extend(TensorDict({"collector": {"traj_ids": torch.zeros(3, dtype=torch.long)}}, [3]))
    with pytest.raises(
        ValueError, match="batch_size=6 is not a whole number of slices of slice_len=4"
    ):
        buffer.sample(6)
    unlabelled = make_slice_replay_buffer(10, 2, 2)
    unlabelled.extend(TensorDict({"x": torch.zeros(3)}, [3]))
    with pytest.raises(KeyError, match="no trajectory ids"):
        unlabelled.sample()


def _configuration(buffer):
    """What a slice buffer is built from: storage, sampler, batch size and transforms."""
    return (
        type(buffer.storage).__name__,
        buffer.storage.max_size,
        type(buffer.sampler).__name__,
        buffer.sampler.slice_len,
        buffer.sampler.traj_key,
        buffer.batch_size,
        repr(list(buffer.transform)),
    )


def _sampled(buffer, seed=0):
    for batch in collector_batches([[5, 2, 9], [13]], 10, 3):
        buffer.extend(batch)
    torch.manual_seed(seed)
    return buffer.sample()


def test_slice_length_names_the_steps_of_a_slice():
    assert list(inspect.signature(make_slice_replay_buffer).parameters)[:3] == [
        "capacity",
        "slice_length",
        "num_slices",
    ]
    assert list(inspect.signature(as_slices).parameters)[:2] == ["batch", "slice_length"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        buffer = make_slice_replay_buffer(100, slice_length=6, num_slices=4)
        viewed = as_slices(TensorDict({"x": torch.arange(12)}, [12]), slice_length=4)
    assert buffer.batch_size == 4 * 6
    assert _sampled(buffer).shape == (4, 6)
    assert viewed.shape == (3, 4)


def test_history_builder_defaults_the_observation_key_like_a_state_buffer():
    parameter = inspect.signature(make_history_replay_buffer).parameters["observation_key"]
    assert (parameter.default, parameter.kind) == ("observation", parameter.KEYWORD_ONLY)
    buffer = make_history_replay_buffer(100, 6, 4)
    assert _configuration(buffer) == _configuration(make_slice_replay_buffer(100, 6, 4))
    with pytest.raises(ValueError, match="observation 'observation' is not a frame stack"):
        make_history_replay_buffer(100, 6, 4, random_shift=4)
