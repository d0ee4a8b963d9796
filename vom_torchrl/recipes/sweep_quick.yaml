# A small sweep that runs on one machine in minutes (12.7 CPU-minutes, docs/scale-out.md): TOM on the quick default's speaker-listener,
# one seed, four trials (two actor learning rates x two batch sizes), sharing one dataset and VAE.
#   vom sweep recipes/sweep_quick.yaml
#   vom sweep recipes/sweep_quick.yaml executor=ray out=runs/sweep_quick_ray   # the same sweep on Ray
# (a key=value that is not a sweep key goes to every trial's pipeline)
# Run it again to resume; the rows land in runs/sweep_quick/trials.csv, the figure beside them.
recipe: null              # null: vom run's embedded default (recipes/run_quick.yaml); else relative to this file
overrides:                # pipeline keys every trial sets (the executor keys among them)
  - arms=[tom]
  - seeds=[0]
  # the quick start's schedule until 2026-12-17, which docs/scale-out.md's figures were measured on
  - train.total_frames=20000
  - train.num_envs=10
  - train.frames_per_batch=250
  - train.warmup_frames=2500
  - train.replay_capacity=30000
  - train.eval_every=2500
  - train.checkpoint_every=5000
out: runs/sweep_quick
method: grid              # grid | optuna
trials: null              # grid: the first N points (null: all); optuna: the study's size
parallel_trials: 4        # trials whose jobs run side by side on the executor
sampler_seed: 0           # optuna's TPE sampler
objective_arm: tom        # the objective: this arm's final greedy return, mean over seeds
direction: maximize
share_stages: true        # trials with equal dataset and VAE settings share the first one's
space:
  train.lr_actor: [1.0e-3, 3.0e-4]
  train.batch_size: [128, 256]
