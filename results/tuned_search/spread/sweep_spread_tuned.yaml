# The tuned thesis recipe's first search (issue: the thesis's result where it can hold): NOM on
# recipes/thesis.yaml's networks and pools at three update ratios, compared at equal training wall
# clock, since on 2 cores an update costs far more than a frame. One seed; the ceiling arm
# (oracle_id) runs beside it in every trial, so each cell also says how the gap moves.
#   vom sweep recipes/sweep_thesis_tuned.yaml task=spread out=runs/tuned_search/spread
# Run it again to resume; the rows land in OUT/trials.csv, the figure beside them.
recipe: vom_torchrl/recipes/thesis.yaml
overrides:
  - arms=[nom,oracle_id]
  - seeds=[0]
  - train.time_limit_s=900  # 15 minutes of training per run, evaluation left out
out: runs/tuned_search
method: grid
trials: null
parallel_trials: 1        # one trial at a time: its two arms already fill two cores
sampler_seed: 0
objective_arm: nom
direction: maximize
share_stages: true
space:
  # updates per frame 1/50 (table 5.2), 1/8 and 1/2, at 2,500 frames per batch
  train.updates_per_batch: [312, 1250]
