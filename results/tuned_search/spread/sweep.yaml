recipe: vom_torchrl/recipes/thesis.yaml
overrides:
- arms=[nom,oracle_id]
- seeds=[0]
- train.time_limit_s=900
- task=spread
out: runs/tuned_search/spread
method: grid
trials: null
parallel_trials: 1
sampler_seed: 0
objective_arm: nom
direction: maximize
share_stages: true
space:
  train.updates_per_batch:
  - 312
  - 1250
