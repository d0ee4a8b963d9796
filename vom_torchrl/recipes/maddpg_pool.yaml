# MADDPG pool pretraining (`vom pretrain-pool TASK --config recipes/maddpg_pool.yaml`): one team per
# seed, per-agent actors and a centralised twin critic, trained with the shared loop and GumbelTD3Loss.
# Keys are those of vom_torchrl/training/config.py:TrainConfig; task, seed and run_dir are set by
# the command. This file is the embedded default (`vom pretrain-pool` loads it first, then --config,
# then overrides): the schedule of the original MADDPG (Lowe et al. 2017; the maddpg-pytorch code
# the thesis built on). One update per 4 frames starved MADDPG of data for hours; this trains a
# predator team in minutes.

variant: maddpg           # the team's own wiring (pretraining/maddpg.py), not a learner variant
num_envs: 100
total_frames: 1500000     # 60,000 episodes of 25 steps
frames_per_batch: 2500    # one episode of every sub-environment per batch
warmup_frames: 25000      # random actions before the first update
updates_per_batch: 25     # one update per 100 frames: frames are cheap, updates are not
batch_size: 1024
replay_capacity: 1000000
gamma: 0.95               # 25-step episodes: a shorter horizon learns faster and loses nothing
lr_actor: 1.0e-2
lr_critic: 1.0e-2
depth: 2                  # 2 layers of 64, as the original MADDPG; small pool files
width: 64
eval_every: 50000
checkpoint_every: 250000  # a checkpoint holds the replay: few, large ones
progress: false
