# The thesis's hyperparameter grid (table 5.1), on its protocol (recipes/thesis.yaml) and on the task
# it tuned on, speaker-listener, with the objective its table 5.2 optimised: the inference agent's
# return (the grid includes the inference network's keys). One seed per configuration.
#   vom sweep recipes/sweep_thesis_table_5_1.yaml executor=slurm slurm.partition=cpu jobs=500
# docs/scale-out.md says what the full grid costs. Where this grid differs from table 5.1:
# - "# layers actor" and "# layers critic" are one key here (train.depth sets both), so the grid
#   has 2 depth values where the thesis crossed 2 x 2;
# - "update frequency" 32 / 50 / 100 is read as in recipes/thesis.yaml, one gradient step per that
#   many collected frames: 50 updates after every 50 x frequency frames over 50 sub-environments
#   (at 32, checkpoints every 96,000 frames, a multiple of its 1,600-frame batch, not 100,000);
# - the thesis pruned configurations "such as the batch size is smaller than the update frequency"
#   without listing them (13,824 left); this grid keeps every point, 10,368 of them.
recipe: thesis.yaml
overrides:
  - task=speaker_listener
  - arms=[inference]
  - seeds=[0]
out: runs/sweep_thesis_table_5_1
method: grid
trials: null
parallel_trials: 32        # on one machine or Ray; on SLURM, jobs= tasks of one array run at once
sampler_seed: 0
objective_arm: inference
direction: maximize
share_stages: true
space:
  train.depth: [3, 4]                                        # layers actor = layers critic
  train.variant_settings.inference.depth: [3, 4]             # layers inference
  train.width: [64, 128, 200]                                # layer size others
  train.lr_actor: [1.0e-4, 1.0e-3]
  train.lr_critic: [1.0e-4, 1.0e-3, 1.0e-2]
  train.variant_settings.inference.lr: [1.0e-4, 1.0e-3]
  train.variant_settings.inference.grad_clip: [0.2, 0.5]     # clipping inference (actor, critic: 0.5)
  train.batch_size: [50, 100, 200]
  update_frequency:
    "32": {train.frames_per_batch: 1600, train.updates_per_batch: 50, train.checkpoint_every: 96000}
    "50": {train.frames_per_batch: 2500, train.updates_per_batch: 50}
    "100": {train.frames_per_batch: 5000, train.updates_per_batch: 50}
  train.tau: [1.0e-3, 1.0e-2]
  train.logit_regularization: [1.0e-3, 1.0e-2]               # actor regulariser
