# Confirmatory hypotheses for walker_stand, fixed before any of their runs started (issue 35).
# The commit that adds this file is the record: seeds 3-7 of both methods were started after it.
# Seeds 0-2 suggested both hypotheses and take no part in the test; every other row of
# comparison.csv, and these two on the pooled 8 seeds, are exploratory.
task: walker_stand
method: mtc_fast_dual
baseline: sac
seeds: [3, 4, 5, 6, 7]
settings: >-
  algo.trained_positions=8 (mtc_fast_dual only) network=small precision=fp32
  replay.capacity=100000 eval.interval_frames=10000 checkpoint.interval_frames=5000
  collector.total_frames=100000; code pinned at 35a6a81; evaluated with recipes/evaluate.py of
  that commit, 30 episodes a level
test:
  name: exact one-sided permutation test of the difference of means (method minus baseline)
  splits: all 252 ways of choosing 5 of the 10 new seeds (smallest possible p is 1/252)
  adjustment: holm
  family: [H1, H2]
  alpha: 0.05
hypotheses:
  - id: H1
    claim: MTC's actions are more predictable than SAC's (the paper's predictability claim)
    metric: predictability_nll
    at: horizon 3
    source: predictability.csv, nll at horizon 3, one value a seed (held-out action NLL)
    better: lower
  - id: H2
    claim: >-
      MTC keeps a larger share of its own clean return under action noise (the paper's
      walker_stand robustness figure)
    metric: robustness_retained
    at: action_noise, mean of perturbed levels
    source: >-
      robustness.csv, perturbation action_noise: a seed's mean return at each level > 0 over its
      mean return at level 0, averaged over the perturbed levels
    better: higher
