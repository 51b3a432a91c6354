"""Update throughput of MTCLoss against TorchRL's SACLoss, in one process.

For each network size it times, on the same actor and critic:

* ``mtc``: a full MTC update: every loss key, one backward, one Adam step per parameter group
  and a soft update of the target critic, on a ``[B, H]`` batch of slices;
* ``sac``: the same for TorchRL's ``SACLoss`` on the ``B`` transitions the slices train;
* ``extras``: the isolated forward+backward of what MTC adds to SAC, run once each: the
  encoder on the ``B * (H + 1)`` observations and both history predictors on ``[B, H]``.

and prints ``mtc / (sac + extras)``: 1.0 means MTC costs exactly SAC plus its extra
networks, i.e. no wasted work. Target: <= 1.15.

    python benchmarks/update_speed.py               # paper (1024 x 2) and small (256 x 2) sizes
    python benchmarks/update_speed.py --sizes 256 --iterations 20
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import SoftUpdate

from torchrl_mtc.modules import make_mtc_networks
from torchrl_mtc.objectives import loss_parameter_groups, make_loss
from torchrl_mtc.objectives.mtc import gaussian_log_prob

OBS_DIM, ACTION_DIM = 24, 6  # walker_walk


def _batch(batch: int, steps: int) -> TensorDict:
    observations = torch.randn(batch, steps + 1, OBS_DIM)
    done = torch.zeros(batch, steps, 1, dtype=torch.bool)
    return TensorDict(
        {
            "observation": observations[:, :-1],
            "action": torch.rand(batch, steps, ACTION_DIM) * 2 - 1,
            "next": {
                "observation": observations[:, 1:],
                "reward": torch.randn(batch, steps, 1),
                "done": done,
                "terminated": done.clone(),
            },
        },
        [batch, steps],
    )


def _updater(loss, keys: tuple[str, ...]) -> Callable[[TensorDict], None]:
    groups = loss_parameter_groups(loss)
    optimizers = [torch.optim.Adam(params, lr=1e-4) for params in groups.values() if params]
    target_update = SoftUpdate(loss, tau=0.01)

    def update(batch: TensorDict) -> None:
        out = loss(batch)
        total = sum(out[key] for key in keys)
        for optimizer in optimizers:
            optimizer.zero_grad(set_to_none=True)
        total.backward()
        for optimizer in optimizers:
            optimizer.step()
        target_update.step()

    return update


def _time_interleaved(steps: dict[str, Callable[[], None]], iterations: int, warmup: int = 3) -> dict[str, float]:
    """Median seconds per call of each step, the steps taking turns so that load hits all alike."""
    for _ in range(warmup):
        for step in steps.values():
            step()
    durations: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(iterations):
        for name, step in steps.items():
            start = time.perf_counter()
            step()
            durations[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) for name, values in durations.items()}


def benchmark(hidden: int, batch: int, steps: int, iterations: int) -> dict[str, float]:
    torch.manual_seed(0)
    spec = Bounded(-1.0, 1.0, shape=(ACTION_DIM,))
    networks = make_mtc_networks(OBS_DIM, spec, actor_hidden=(hidden, hidden), critic_hidden=(hidden, hidden))
    mtc = make_loss("mtc", networks, history_length=steps)
    sac = make_loss("sac", networks)
    data = _batch(batch, steps)
    transitions = data[:, -1].clone()

    mtc_update = _updater(mtc, mtc.loss_keys)
    sac_update = _updater(sac, ("loss_qvalue", "loss_actor", "loss_alpha"))

    encoder, q_eta, q_chi = networks.encoder, networks.dynamics_predictor, networks.action_predictor
    observations = torch.cat([data["observation"], data["next", "observation"][:, -1:]], 1)
    last = torch.full((batch,), steps - 1)

    def extras() -> None:
        with set_exploration_type(ExplorationType.RANDOM):
            _, _, z = encoder.encode(observations)
        total = z.sum()
        for predictor, target in ((q_eta, z[:, -1]), (q_chi, data["action"][:, -1])):
            loc, scale = predictor.predict(z[:, :steps], data["action"], last)
            total = total + gaussian_log_prob(target, loc, scale).sum()
        total.backward()

    return _time_interleaved(
        {"mtc": lambda: mtc_update(data), "sac": lambda: sac_update(transitions), "extras": extras}, iterations
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1024, 256], help="actor/critic hidden width")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--history", type=int, default=8)
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"B={args.batch} H={args.history} torch threads={torch.get_num_threads()}")
    print(f"{'hidden':>8} {'mtc/s':>8} {'sac/s':>8} {'extras/s':>9} {'mtc/sac':>8} {'mtc/(sac+extras)':>17}")
    for hidden in args.sizes:
        t = benchmark(hidden, args.batch, args.history, args.iterations)
        print(
            f"{hidden:>8} {1 / t['mtc']:>8.2f} {1 / t['sac']:>8.2f} {1 / t['extras']:>9.2f} "
            f"{t['mtc'] / t['sac']:>8.2f} {t['mtc'] / (t['sac'] + t['extras']):>17.2f}"
        )


if __name__ == "__main__":
    main()
