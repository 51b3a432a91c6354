"""What the losses compute does not change: each preset's fp32 outputs and gradients, for the
weights, batch and sampling seed recorded in ``fixtures/golden_losses.pt``, are bit for bit
those of the commit that wrote the file (``fixtures/write_golden_losses.py``) on a CPU of the
instruction set it was written on (``cpu_capability``). Another instruction set's fp32 kernels
sum in another order: there they agree within ``OTHER_CPU_TOLERANCE``, relative to each
tensor's largest value."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from tests.golden import GOLDEN_CASES, GOLDEN_PATH, build_case, loss_and_gradients
from torchrl_mtc.data import unread_policy_entries

GOLDEN = torch.load(GOLDEN_PATH, weights_only=True)
# the file was written on an AVX2-only CPU (AMD Zen 3); on an AVX512 one (Xeon, AMX) the cases differ
# by 1.8e-7 to 5.7e-6 (sac_history), each tensor relative to its largest value
WRITTEN_ON = GOLDEN.get("cpu_capability", "AVX2")
OTHER_CPU_TOLERANCE = 1e-5


def _mismatches(expected: dict[str, torch.Tensor], actual: dict[str, torch.Tensor]) -> list[str]:
    problems = [f"{key}: missing" for key in expected if key not in actual]
    problems += [f"{key}: not in the golden file" for key in actual if key not in expected]
    tolerance = 0.0 if torch.backends.cpu.get_cpu_capability() == WRITTEN_ON else OTHER_CPU_TOLERANCE
    for key in expected.keys() & actual.keys():
        if not torch.equal(expected[key], actual[key]):
            scale = expected[key].abs().max().clamp_min(1e-12)
            difference = (expected[key].float() - actual[key].float()).abs().max() / scale
            if difference > tolerance:
                problems.append(f"{key}: differs (max relative difference {difference.item():.2e})")
    return problems


@pytest.mark.parametrize("lean", [False, True], ids=["as_stored", "lean"])
@pytest.mark.parametrize("name", list(GOLDEN_CASES))
def test_loss_outputs_and_gradients_match_the_golden_file(name, lean):
    """``lean``: the same batch without the entries a lean replay leaves out."""
    case = GOLDEN["cases"][name]
    _, _, loss, actor = build_case(name)
    loss.load_state_dict(case["state_dict"])
    batch = TensorDict(case["batch"], batch_size=case["batch_size"])
    if lean:
        unread = unread_policy_entries(actor, loss)
        assert unread and any(key in batch.keys(True) for key in unread)
        batch = batch.exclude(*unread)
    outputs, gradients = loss_and_gradients(loss, batch)
    problems = _mismatches(case["outputs"], outputs) + _mismatches(case["gradients"], gradients)
    assert not problems, f"{name} (golden file of commit {GOLDEN['commit'][:10]}): " + "; ".join(problems)
