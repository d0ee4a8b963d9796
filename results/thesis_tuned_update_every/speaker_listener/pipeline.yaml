imports: []
task: speaker_listener
pool: thesis
seeds:
- 0
- 1
- 2
out: runs/thesis_tuned/speaker_listener_update_every
jobs: 2
progress: false
executor: local
ray_address: null
slurm:
  partition: null
  time_min: 180
  cpus_per_job: 1
  mem_gb: null
  folder: null
  cluster: null
  additional_parameters: {}
  array_parallelism: null
  max_array_size: null
dataset_episodes: 200
held_out_fraction: 0.2
opponent_model:
  kind: vae
  steps: 2000
  rounds_per_batch: 4
  lr: 0.001
  beta: 0.01
  lam: 1.0
  z_dim: 10
  width: 100
  seed: 0
  log_every: 100
opponent_model_per_seed: true
train:
  imports: []
  task: speaker_listener
  backend: vmas
  variant: nom
  learner: gumbel_td3
  pool: scripted
  switch_prob: 0.0
  opponent_model: null
  variant_settings:
    inference:
      lr: 0.0001
      depth: 4
      width: 200
      target_network: true
      critic_input: inference
      warm_start_episodes: 0
      warm_start_updates: 0
      update_every: 1
      grad_clip: 0.2
      batch_episodes: null
  seed: 0
  num_envs: 50
  total_frames: 1000000
  time_limit_s: null
  frames_per_batch: 2500
  warmup_frames: 10000
  updates_per_batch: 50
  batch_size: 100
  replay_capacity: 1000000
  actor_update_every: 1
  gamma: 0.9
  tau: 0.01
  lr_actor: 0.0001
  lr_critic: 0.001
  depth: 4
  width: 200
  grad_clip: 0.5
  logit_regularization: 0.001
  normalize_rewards: true
  gumbel_temperature: 1.0
  gumbel_temperature_end: null
  gumbel_anneal_frames: 0
  recurrent: false
  recurrent_width: 64
  convention_weight: 0.0
  convention: null
  eval_every: 25000
  eval_episodes: 100
  checkpoint_every: 100000
  run_dir: null
  wandb: false
  wandb_project: vom-torchrl
  threads: 1
  compile: false
  device: cpu
  progress: false
arms:
- nom
- oracle_id
- ivc_every2
- ivcw_every2
- inference_vae_critics
- inference
- ivc_every4
- ivcw_every4
define_arms:
  ivc_every2:
    variant: inference
    variant_settings:
      inference:
        critic_input: embedding
        target_network: false
        update_every: 2
  ivcw_every2:
    variant: inference
    variant_settings:
      inference:
        critic_input: embedding
        target_network: false
        warm_start_episodes: 10000
        warm_start_updates: 10000
        update_every: 2
  ivc_every4:
    variant: inference
    variant_settings:
      inference:
        critic_input: embedding
        target_network: false
        update_every: 4
  ivcw_every4:
    variant: inference
    variant_settings:
      inference:
        critic_input: embedding
        target_network: false
        warm_start_episodes: 10000
        warm_start_updates: 10000
        update_every: 4
identification_episodes: 1000
iicr_arm: tom
iicr_episodes: 500
eval_pools: []
eval_pool_episodes: 100
eval_switch_probs: []
holdout: null
