# MADDPG pool pretraining (`vom pretrain-pool TASK --config recipes/maddpg_pool.yaml`): one team per
# seed, per-agent actors and a centralised twin critic, trained with the shared loop and GumbelTD3Loss.
# Keys are those of vom_torchrl/training/config.py:TrainConfig; task, seed, variant and run_dir are
# set by the command. These are the embedded defaults (POOL_DEFAULTS), spelled out.

backend: vmas             # vectorised: 20 sub-environments step as one
num_envs: 20
total_frames: 60000
frames_per_batch: 500
warmup_frames: 5000
updates_per_batch: 125    # one update per 4 frames
batch_size: 256
replay_capacity: 60000
gamma: 0.95               # 25-step episodes: a shorter horizon learns faster and loses nothing
tau: 0.01
lr_actor: 1.0e-3
lr_critic: 1.0e-3
depth: 3                  # small teams keep the shipped pool files small
width: 64
grad_clip: 0.5
logit_regularization: 1.0e-3
normalize_rewards: true
eval_every: 5000
eval_episodes: 50
checkpoint_every: 10000
threads: 1
progress: false
