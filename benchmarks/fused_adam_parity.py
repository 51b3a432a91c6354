"""Learning with the recipe's fused Adams against stock Adam: the same run to float tolerance.

Two copies of one MTC loss (K = 8, fp32, 256 x 2, walker_walk shapes) take ``--updates``
updates on the same fixed-seed batches, one with ``make_optimizers(fused=True)`` (the recipe's),
one with stock ``torch.optim.Adam``. Prints the largest relative difference of the loss keys
over the run and of each parameter tensor (in norm) at its end.

    python benchmarks/fused_adam_parity.py --updates 2000
"""

from __future__ import annotations

import argparse
import copy

import torch
from torchrl.data import Bounded
from torchrl.objectives import SoftUpdate
from update_speed import ACTION_DIM, OBS_DIM, _batch

from torchrl_mtc.modules import make_mtc_networks
from torchrl_mtc.objectives import loss_parameter_groups, make_loss
from torchrl_mtc.training import UpdateStep, make_optimizers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=2000)
    parser.add_argument("--hidden", type=int, default=256)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    hidden = (args.hidden, args.hidden)
    networks = make_mtc_networks(
        OBS_DIM, Bounded(-1.0, 1.0, shape=(ACTION_DIM,)), actor_hidden=hidden, critic_hidden=hidden
    )
    losses = {"fused": make_loss("mtc", networks, history_length=8, trained_positions=8)}
    losses["stock"] = copy.deepcopy(losses["fused"])
    steps = {
        name: UpdateStep(
            loss,
            make_optimizers(loss_parameter_groups(loss), 1e-4, 1e-3, fused=name == "fused"),
            SoftUpdate(loss, tau=0.01),
            2,
        )
        for name, loss in losses.items()
    }
    worst: dict[str, float] = {}
    for update in range(args.updates):
        batch = _batch(32, 15)
        outs = {}
        for name, step in steps.items():
            torch.manual_seed(update)
            outs[name] = step(batch)
        for key in steps["fused"].loss_keys:
            a, b = outs["fused"][key].item(), outs["stock"][key].item()
            worst[key] = max(worst.get(key, 0.0), abs(a - b) / max(abs(b), 1e-8))
        if (update + 1) % 500 == 0:
            print(f"{update + 1} updates: largest relative loss difference so far "
                  + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()), flush=True)
    differences = sorted(
        (
            ((a - b).norm() / b.norm().clamp_min(1e-8)).item(),
            name,
        )
        for (name, a), b in zip(
            losses["fused"].named_parameters(), losses["stock"].parameters(), strict=True
        )
    )
    print(
        f"after {args.updates} updates, relative difference |fused - stock| / |stock| of each "
        "parameter tensor, largest three: "
        + ", ".join(f"{name} {value:.1e}" for value, name in differences[-3:])
        + f"; median {differences[len(differences) // 2][0]:.1e}"
    )


if __name__ == "__main__":
    main()
