# Meta-World peg-insert-side: the paper used v2; the installable release has v3 of the same task.
# The paper gives no Meta-World I_p; this uses the state-task default.
name: peg-insert-side
family: metaworld
domain: null
task: peg-insert-side-v3
episode_length: 500
target_bound: -7.0
batch_size: 256
