import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import DMControlEnv

from torchrl_mtc.data import (
    FramePool,
    RandomShift,
    RandomShiftTransform,
    make_pixel_slice_replay_buffer,
    make_slice_replay_buffer,
    shift_images,
)
from torchrl_mtc.envs.pixels import PLANET_ACTION_REPEAT, make_dmc_pixel_env
from torchrl_mtc.modules import make_pixel_mtc_networks
from torchrl_mtc.modules.encoder import DetachedTrunk
from torchrl_mtc.modules.pixels import SACAEConvTrunk, conv_output_size
from torchrl_mtc.objectives import MTCLoss, loss_parameter_groups

PIXEL_KEYS = ["pixels", ("next", "pixels")]

EPISODE_STEPS = 15


@pytest.fixture(scope="module")
def rollout():
    """60 real cartpole pixel transitions in 3 collector batches, episodes cut at 15 steps."""
    env = make_dmc_pixel_env("cartpole", "swingup", seed=0)
    collector = Collector(
        env, None, frames_per_batch=20, total_frames=60, max_frames_per_traj=EPISODE_STEPS
    )
    batches = [batch.clone() for batch in collector]
    collector.shutdown()
    return batches


def _filled(buffer, batches):
    for batch in batches:
        buffer.extend(batch)
    return buffer


def _render(env):
    frame = env.base_env._env.physics.render(height=84, width=84, camera_id=0)
    return torch.from_numpy(frame.copy()).permute(2, 0, 1)


class TestConvTrunk:
    def test_layers_and_output_sizes(self):
        trunk = SACAEConvTrunk()
        convs = [m for m in trunk.convs if isinstance(m, nn.Conv2d)]
        assert [(c.in_channels, c.out_channels, c.kernel_size, c.stride) for c in convs] == [
            (9, 32, (3, 3), (2, 2)),
            *[(32, 32, (3, 3), (1, 1))] * 3,
        ]
        assert all(c.padding == (0, 0) for c in convs)
        shapes = []
        hooks = [
            m.register_forward_hook(lambda m, i, o: shapes.append(tuple(o.shape[1:])))
            for m in convs
        ]
        out = trunk(torch.randint(0, 256, (2, 3, 9, 84, 84), dtype=torch.uint8))
        for hook in hooks:
            hook.remove()
        assert shapes == [(32, 41, 41), (32, 39, 39), (32, 37, 37), (32, 35, 35)]
        linear, norm, tanh = trunk.head
        assert (linear.in_features, linear.out_features) == (32 * 35 * 35, 50)
        assert isinstance(norm, nn.LayerNorm) and isinstance(tanh, nn.Tanh)
        assert out.shape == (2, 3, 50) and bool((out.abs() < 1).all())
        assert [conv_output_size(84, n) for n in (2, 4, 6)] == [39, 35, 31]

    def test_uint8_and_float_pixels_are_scaled_alike(self):
        trunk = SACAEConvTrunk()
        pixels = torch.randint(0, 256, (4, 9, 84, 84), dtype=torch.uint8)
        torch.testing.assert_close(trunk(pixels), trunk(pixels.float()))
        with pytest.raises(ValueError, match="expected pixels of shape"):
            trunk(torch.zeros(4, 3, 84, 84))

    def test_detached_trunk(self):
        trunk = SACAEConvTrunk()
        pixels = torch.randint(0, 256, (2, 9, 84, 84), dtype=torch.uint8)
        features = DetachedTrunk(trunk)(pixels)
        assert not features.requires_grad
        torch.testing.assert_close(features, trunk(pixels))


class TestTrunkSharing:
    def test_critic_trains_the_trunk_actor_does_not(self, rollout):
        rb = make_pixel_slice_replay_buffer(
            100, 3, 4, pixels_key="pixels", augmentation=RandomShiftTransform(4, PIXEL_KEYS)
        )
        _filled(rb, rollout)
        torch.manual_seed(0)
        batch = rb.sample()
        assert batch.shape == (4, 3) and batch["pixels"].dtype == torch.uint8
        env_spec = make_dmc_pixel_env("cartpole", "swingup").action_spec
        nets = make_pixel_mtc_networks(
            env_spec,
            encoder_hidden=(32,),
            actor_hidden=(32,),
            critic_hidden=(32,),
            predictor_lstm_hidden=16,
            predictor_mlp_hidden=(16,),
            observation_key="pixels",
        )
        loss = MTCLoss(
            nets.encoder,
            nets.policy,
            nets.qvalue,
            nets.dynamics_predictor,
            nets.action_predictor,
            history_length=3,
            bound_weight=1e-4,
        )
        trunk = nets.trunk
        assert trunk is nets.qvalue.module.trunk is nets.encoder.trunk.trunk
        # One trunk for both twin critics and their targets: none of its weights were copied.
        assert all("conv" not in str(key) for key in loss.qvalue_network_params.keys(True, True))
        out = loss(batch)

        out["loss_qvalue"].backward(retain_graph=True)
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in trunk.parameters())
        assert all(p.grad is None for p in nets.encoder.net.parameters())
        loss.zero_grad(set_to_none=True)

        (out["loss_actor"] + out["loss_predictor"]).backward()
        assert all(p.grad is None for p in trunk.parameters())
        assert any(
            p.grad is not None and p.grad.abs().sum() > 0 for p in nets.encoder.net.parameters()
        )

        groups = loss_parameter_groups(loss)
        trunk_ids = {id(p) for p in trunk.parameters()}
        assert trunk_ids <= {id(p) for p in groups["loss_qvalue"]}
        assert not trunk_ids & {id(p) for p in groups["loss_actor"]}


class TestPixelEnv:
    def test_frames_are_stacked_oldest_first(self):
        env = make_dmc_pixel_env("cartpole", "swingup", seed=1)
        td = env.reset()
        frames = [_render(env)] * 3
        assert td["pixels"].dtype == torch.uint8 and td["pixels"].shape == (9, 84, 84)
        assert torch.equal(td["pixels"], torch.cat(frames))
        for _ in range(3):
            td = env.step(td.set("action", torch.ones(1)))
            frames.append(_render(env))
            assert torch.equal(td["next", "pixels"], torch.cat(frames[-3:]))
            assert torch.equal(td["next", "pixels"][-3:], frames[-1])
            td = td["next"]
        assert not torch.equal(frames[-1], frames[-2])

    def test_action_repeat_renders_once_per_agent_step(self):
        env = make_dmc_pixel_env("cartpole", "swingup", seed=0)
        physics = env.base_env._env.physics
        calls = {"render": 0, "step": 0}

        def counting(name, method):
            def wrapper(*args, **kwargs):
                calls[name] += 1
                return method(*args, **kwargs)

            return wrapper

        physics.render = counting("render", physics.render)
        physics.step = counting("step", physics.step)
        td = env.rollout(1000, break_when_any_done=True)
        repeat = PLANET_ACTION_REPEAT["cartpole"]
        assert td.shape == (1000 // repeat,)
        assert calls == {"render": td.shape[0] + 1, "step": 1000}
        assert td["next", "truncated"][-1].item() and not td["next", "terminated"].any()

    def test_rewards_are_summed_over_the_repeat(self):
        pixel_env = make_dmc_pixel_env("walker", "walk", seed=3)
        state_env = DMControlEnv("walker", "walk")
        state_env.set_seed(3)
        repeat = PLANET_ACTION_REPEAT["walker"]
        action = torch.full((6,), 0.3)
        pixel_rewards = pixel_env.rollout(3, lambda td: td.set("action", action))["next", "reward"]
        state_rewards = state_env.rollout(3 * repeat, lambda td: td.set("action", action.double()))
        expected = state_rewards["next", "reward"].view(3, repeat).sum(-1, keepdim=True)
        torch.testing.assert_close(pixel_rewards, expected.float())

    def test_unknown_domain_needs_an_action_repeat(self):
        with pytest.raises(ValueError, match="pass action_repeat"):
            make_dmc_pixel_env("hopper", "hop")


class TestRandomShift:
    def test_known_translation_with_replicate_border(self):
        image = torch.randperm(84 * 84).view(1, 1, 84, 84).expand(2, 3, 84, 84)
        for dy, dx in [(3, -2), (-4, 4), (0, 1)]:
            out = shift_images(image, torch.tensor([dy, dx]))
            rows = (torch.arange(84) + dy).clamp(0, 83)
            cols = (torch.arange(84) + dx).clamp(0, 83)
            assert torch.equal(out, image[..., rows[:, None], cols[None, :]])
            assert torch.equal(
                out[..., 10:70, 10:70], image[..., 10 + dy : 70 + dy, 10 + dx : 70 + dx]
            )
        out = shift_images(image, torch.tensor([-4, 0]))
        assert torch.equal(out[..., :5, :], image[..., :1, :].expand(2, 3, 5, 84))

    @staticmethod
    def _unique_images(*batch_shape):
        """Images whose 84 * 84 pixel values are all distinct, so that a shift is identifiable."""
        planes = torch.stack([torch.randperm(84 * 84) for _ in range(int(np.prod(batch_shape)))])
        return planes.view(*batch_shape, 1, 84, 84).expand(*batch_shape, 9, 84, 84)

    @staticmethod
    def _recover(shifted, image):
        """The (dy, dx) that moved ``image`` to ``shifted``, checked on the whole image."""
        plane = image.reshape(-1, 84, 84)[0]
        centre = shifted.reshape(-1, 84, 84)[0, 42, 42]
        row, col = (plane == centre).nonzero()[0].tolist()
        shift = (row - 42, col - 42)
        assert torch.equal(shift_images(image, torch.tensor(shift)), shifted)
        return shift

    def test_module_shifts_each_image_independently(self):
        images = self._unique_images(32)
        out = RandomShift(4, generator=torch.Generator().manual_seed(0))(images)
        shifts = [self._recover(out[i], images[i]) for i in range(len(images))]
        assert all(max(abs(dy), abs(dx)) <= 4 for dy, dx in shifts)
        assert len(set(shifts)) > 8
        pixels = torch.randint(0, 256, (4, 9, 84, 84), dtype=torch.uint8)
        out = RandomShift(4)(pixels)
        assert out.shape == pixels.shape and out.dtype == torch.uint8
        floats = RandomShift(4)(pixels.float() / 255)
        assert floats.dtype == torch.float32 and 0 <= floats.min() and floats.max() <= 1

    def test_transform_shares_the_shift_along_each_slice(self):
        frames = self._unique_images(6, 4)
        batch = TensorDict({"pixels": frames[:, :3], "next": {"pixels": frames[:, 1:]}}, [6, 3])
        out = RandomShiftTransform(4, PIXEL_KEYS, generator=torch.Generator().manual_seed(1))(batch.clone())
        assert torch.equal(out["next", "pixels"][:, :-1], out["pixels"][:, 1:])
        shifts = []
        for b in range(6):
            shift = self._recover(out["pixels"][b], batch["pixels"][b])
            assert self._recover(out["next", "pixels"][b], batch["next", "pixels"][b]) == shift
            shifts.append(shift)
        assert len(set(shifts)) > 1


class TestPixelReplay:
    @pytest.mark.parametrize(
        "capacity, frame_capacity, memmap",
        [(100, None, False), (40, 60, False), (40, 60, True)],
        ids=["fits", "wraps-around", "memmap"],
    )
    def test_sample_equals_naive_buffer(self, rollout, tmp_path, capacity, frame_capacity, memmap):
        naive = _filled(make_slice_replay_buffer(capacity, 3, 8), rollout)
        compact = _filled(
            make_pixel_slice_replay_buffer(
                capacity,
                3,
                8,
                frame_capacity=frame_capacity,
                pixels_key="pixels",
                scratch_dir=tmp_path if memmap else None,
            ),
            rollout,
        )
        saw_episode_start = False
        for seed in range(6):
            torch.manual_seed(seed)
            expected = naive.sample()
            torch.manual_seed(seed)
            sample = compact.sample()
            assert set(sample.keys(True, True)) == set(expected.keys(True, True))
            assert sample["pixels"].shape == (8, 3, 9, 84, 84)
            assert sample["pixels"].dtype == sample["next", "pixels"].dtype == torch.uint8
            assert (sample == expected).all()
            saw_episode_start |= not bool(sample["collector", "mask"].all())
        assert saw_episode_start
        if memmap:
            assert (tmp_path / "frames" / "frames.memmap").exists()

    @pytest.mark.parametrize("memmap", [False, True], ids=["ram", "memmap"])
    def test_dump_and_load_restore_the_frames(self, rollout, tmp_path, memmap):
        def make(name):
            return make_pixel_slice_replay_buffer(
                40,
                3,
                8,
                frame_capacity=60,
                pixels_key="pixels",
                scratch_dir=tmp_path / name if memmap else None,
            )

        buffer = _filled(make("a"), rollout[:2])
        buffer.dumps(tmp_path / "dump")
        restored = make("b")
        restored.loads(tmp_path / "dump")
        for rb in (buffer, restored):  # trajectories open in the pool go on after the dump
            rb.extend(rollout[2])
        pools = [
            next(t for t in rb.transform if isinstance(t, FramePool)) for rb in (buffer, restored)
        ]
        assert pools[0].frames_written == pools[1].frames_written
        for seed in range(3):
            torch.manual_seed(seed)
            expected = buffer.sample()
            torch.manual_seed(seed)
            assert (restored.sample() == expected).all()

    def test_prefetch_samples_while_extending(self, rollout):
        rb = make_pixel_slice_replay_buffer(100, 3, 8, pixels_key="pixels", prefetch=2)
        rb.extend(rollout[0])
        for batch in rollout[1:]:
            sample = rb.sample()
            rb.extend(batch)
            real = sample["collector", "mask"][:, 1:]
            shifted = sample["next", "pixels"][:, :-1] == sample["pixels"][:, 1:]
            assert shifted.flatten(2).all(-1)[real].all()

    def test_bytes_per_transition(self, rollout):
        capacity = 100
        naive = _filled(make_slice_replay_buffer(capacity, 3, 8), rollout)
        compact = _filled(make_pixel_slice_replay_buffer(capacity, 3, 8, pixels_key="pixels"), rollout)
        pool = next(t for t in compact.transform if isinstance(t, FramePool))
        naive_bytes = naive.storage[:].bytes() / len(naive)
        compact_bytes = compact.storage[:].bytes() / len(compact) + pool.nbytes / capacity
        assert compact_bytes <= 0.55 * naive_bytes
        # 60 transitions in 4 episodes: one frame each, plus 3 per episode start.
        assert pool.frames_written == 60 + 4 * 3

    def test_evicted_frames_raise(self):
        frames = torch.randint(0, 256, (12, 3, 8, 8), dtype=torch.uint8)
        windows = torch.stack([frames[(torch.arange(3) + t - 2).clamp(min=0)] for t in range(12)])
        steps = TensorDict(
            {
                "pixels": windows[:-1].flatten(1, 2),
                "next": {
                    "pixels": windows[1:].flatten(1, 2),
                    "done": torch.zeros(11, 1, dtype=torch.bool),
                },
                "collector": {"traj_ids": torch.zeros(11, dtype=torch.long)},
            },
            [11],
        )
        pool = FramePool(capacity=9, pixels_key="pixels")
        first = pool.inv(steps[:5])
        assert torch.equal(pool(first.clone())["pixels"], steps[:5]["pixels"])
        later = pool.inv(steps[5:])
        assert torch.equal(pool(later.clone())["next", "pixels"], steps[5:]["next", "pixels"])
        with pytest.raises(RuntimeError, match="raise frame_capacity"):
            pool(first)

    def test_rejects_stacks_that_are_not_shifted_frames(self):
        pixels = torch.randint(0, 256, (4, 9, 8, 8), dtype=torch.uint8)
        steps = TensorDict(
            {
                "pixels": pixels,
                "next": {"pixels": pixels, "done": torch.zeros(4, 1, dtype=torch.bool)},
                "collector": {"traj_ids": torch.zeros(4, dtype=torch.long)},
            },
            [4],
        )
        with pytest.raises(ValueError, match="shifted by one frame"):
            FramePool(capacity=32, pixels_key="pixels").inv(steps)


def test_planet_action_repeats():
    # As the PlaNet benchmark gives them: 8 on cartpole, 2 on finger and walker, 4 on the rest.
    domains_by_repeat = {
        8: ["cartpole"],
        2: ["finger", "walker"],
        4: ["cheetah", "ball_in_cup", "reacher"],
    }
    assert PLANET_ACTION_REPEAT == {
        domain: repeat for repeat, domains in domains_by_repeat.items() for domain in domains
    }
    assert np.all([1000 % repeat == 0 for repeat in PLANET_ACTION_REPEAT.values()])


def test_action_noise_and_mass_scaling_work_on_pixel_envs():
    from torchrl_mtc.envs import apply_perturbations, find_mujoco_model

    env = apply_perturbations(
        make_dmc_pixel_env("cartpole", "swingup", seed=0),
        action_noise_std=0.5,
        mass_scale=2.0,
        executed_action_key="executed_action",
    )
    base = make_dmc_pixel_env("cartpole", "swingup", seed=0)
    scaled, original = find_mujoco_model(env).body_mass, find_mujoco_model(base).body_mass
    env.reset()
    assert np.allclose(scaled, 2.0 * original)
    td = env.rand_step(env.reset())
    assert td["pixels"].dtype == torch.uint8 and td["pixels"].shape == (9, 84, 84)
    assert not torch.equal(td["action"], td["executed_action"])
    assert (td["executed_action"].abs() <= 1).all()
