"""Update cost of the recipe's MTC update against TorchRL's SACLoss with stock Adam, in one process.

Every step is a full update as ``recipes/mtc_sac.py`` runs it: ``UpdateStep`` over the loss,
the optimizers ``make_optimizers`` builds (one fused Adam per loss key), a soft target update
every second call. Each trains ``--batch`` transitions:

* ``mtcK bf16``: ``MTCLoss(trained_positions=K, precision="bf16")`` on ``--batch / K`` slices of
  ``H + K - 1`` steps (the quick start's and the reports' settings);
* ``mtcK fp32``: the same in float32;
* ``mtc fp32``: the paper's estimator, K = 1, ``--batch`` slices of ``H`` steps;
* ``sac bf16`` / ``sac fp32``: TorchRL's ``SACLoss`` on the same actor and critic through the
  recipe's path (fused Adam; bf16: the forward under ``torch.autocast``);
* ``stock sac fp32``: the baseline of the targets: ``SACLoss`` with stock ``torch.optim.Adam``
  (unfused, one per loss key), float32.

The steps take turns so that load hits all alike; ratios of the median seconds per trained
transition are printed with the targets of the speed work:

* ``mtcK bf16 / stock sac fp32`` at 256 x 2: <= 1.4;
* ``mtcK / sac`` at the same precision at 1024 x 2: <= 1.2.

    python benchmarks/update_speed.py --iterations 20
    python benchmarks/update_speed.py --sizes 256 --trained-positions 4
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.objectives import LossModule, SoftUpdate

from torchrl_mtc.modules import make_mtc_networks
from torchrl_mtc.objectives import loss_parameter_groups, make_loss
from torchrl_mtc.training import UpdateStep, make_optimizers

OBS_DIM, ACTION_DIM = 24, 6  # walker_walk
TARGETS = {"mtcK bf16 / stock sac fp32": (256, 1.4), "mtcK / sac": (1024, 1.2)}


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


def _recipe_update(
    loss: LossModule, *, fused: bool = True, autocast: torch.dtype | None = None
) -> UpdateStep:
    """The recipe's update of ``loss``: ``UpdateStep`` with ``make_optimizers``'s Adams."""
    optimizers = make_optimizers(loss_parameter_groups(loss), lr=1e-4, alpha_lr=1e-4, fused=fused)
    return UpdateStep(loss, optimizers, SoftUpdate(loss, tau=0.01), 2, autocast=autocast)


def _time_interleaved(
    steps: dict[str, Callable[[], object]], iterations: int, warmup: int = 3
) -> dict[str, float]:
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


def benchmark(
    hidden: int, batch: int, history: int, trained_positions: int, iterations: int
) -> dict[str, float]:
    """Median seconds per trained transition of each update."""
    torch.manual_seed(0)
    spec = Bounded(-1.0, 1.0, shape=(ACTION_DIM,))

    def networks():
        return make_mtc_networks(
            OBS_DIM, spec, actor_hidden=(hidden, hidden), critic_hidden=(hidden, hidden)
        )

    slices = _batch(batch, history)
    transitions = slices[:, -1].clone()
    fast_slices = _batch(batch // trained_positions, history + trained_positions - 1)
    fast = {"history_length": history, "trained_positions": trained_positions}
    updates = {
        "mtcK bf16": (
            _recipe_update(make_loss("mtc", networks(), **fast, precision="bf16")),
            fast_slices,
        ),
        "mtcK fp32": (_recipe_update(make_loss("mtc", networks(), **fast)), fast_slices),
        "mtc fp32": (_recipe_update(make_loss("mtc", networks(), history_length=history)), slices),
        "sac bf16": (
            _recipe_update(make_loss("sac", networks()), autocast=torch.bfloat16),
            transitions,
        ),
        "sac fp32": (_recipe_update(make_loss("sac", networks())), transitions),
        "stock sac fp32": (_recipe_update(make_loss("sac", networks()), fused=False), transitions),
    }
    steps = {name: (lambda u=update, b=data: u(b)) for name, (update, data) in updates.items()}
    seconds = _time_interleaved(steps, iterations)
    trained = {name: data.batch_size[0] * (trained_positions if name.startswith("mtcK") else 1)
               for name, (_, data) in updates.items()}
    return {name: value / trained[name] for name, value in seconds.items()}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--sizes", type=int, nargs="+", default=[256, 1024], help="actor/critic hidden width"
    )
    parser.add_argument("--batch", type=int, default=256, help="trained transitions per update")
    parser.add_argument("--history", type=int, default=8, help="H, history_length")
    parser.add_argument(
        "--trained-positions", type=int, default=8, help="K of the fast MTC settings"
    )
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = parser.parse_args()
    batch, history, positions = args.batch, args.history, args.trained_positions
    if batch % positions:
        parser.error(f"--batch={batch} is not a multiple of --trained-positions={positions}")
    torch.set_num_threads(args.threads)
    print(
        f"trained transitions per update={batch} H={history} K={positions} (mtcK: "
        f"{batch // positions} slices of {history + positions - 1} steps) "
        f"torch threads={torch.get_num_threads()} iterations={args.iterations}"
    )
    columns = {
        "mtcK bf16 / stock sac fp32": lambda t: t["mtcK bf16"] / t["stock sac fp32"],
        "mtcK / sac bf16": lambda t: t["mtcK bf16"] / t["sac bf16"],
        "mtcK / sac fp32": lambda t: t["mtcK fp32"] / t["sac fp32"],
        "mtc / sac fp32": lambda t: t["mtc fp32"] / t["sac fp32"],
        "stock / fused sac fp32": lambda t: t["stock sac fp32"] / t["sac fp32"],
        "fp32 / bf16 mtcK": lambda t: t["mtcK fp32"] / t["mtcK bf16"],
    }
    print(f"{'hidden':>8} " + " ".join(f"{name:>{len(name)}}" for name in columns))
    verdicts = []
    for hidden in args.sizes:
        t = benchmark(hidden, batch, history, positions, args.iterations)
        ratios = {name: ratio(t) for name, ratio in columns.items()}
        print(f"{hidden:>8} " + " ".join(f"{ratios[name]:>{len(name)}.2f}" for name in columns))
        for target, (size, limit) in TARGETS.items():
            if size != hidden:
                continue
            measured = (
                [ratios[target]]
                if target in ratios
                else [ratios[f"{target} bf16"], ratios[f"{target} fp32"]]
            )
            met = all(value <= limit for value in measured)
            figures = " / ".join(f"{value:.2f}" for value in measured)
            verdicts.append(
                f"target {target} <= {limit} at {hidden} x 2: {figures} "
                f"({'met' if met else 'NOT met'})"
            )
    print("\n".join(verdicts))


if __name__ == "__main__":
    main()
