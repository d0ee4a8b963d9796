# The main job's embedded default: `vom run` loads this file over the defaults of
# vom_torchrl/pipeline/config.py:PipelineConfig (which comments every key, and holds those this file
# leaves alone), then a recipe given with --config, then key=value overrides; nested keys with dots:
#   vom run speaker_listener seeds=[0,1,2,3] train.total_frames=60000 arms=[nom,tom,grover,inference]
# This file carries only what the quick default changes, each on its own commented line.

# stage 2: embedding networks, trained once per run folder (vae for tom/inference, grover for grover)
opponent_model:
  steps: 600              # a quick model: the thesis-size recipe trains 2,000 steps
  rounds_per_batch: 4     # algorithm 1 rounds per batch: M * (M - 1) triplets each

# stage 3: the arms. Each is `train` below changed by its keys in recipes/arms.yaml
# (random, nom, oracle_id, tom, grover, inference, inference_warm, inference_vae_critics,
# inference_oa, inference_o, inference_ar);
# `define_arms` adds arms or changes them, e.g. define_arms: {tom_slow: {variant: tom, lr_actor: 1.0e-4}}
train:                    # TrainConfig keys (training/config.py comments them); smaller than the thesis's
  # data-rich: frames are cheap and updates are not (docs/performance.md), so 100 sub-environments
  # collect 2,500 frames per 125 updates (one update per 20 frames): 7,750 updates per run
  total_frames: 160000
  num_envs: 100
  frames_per_batch: 2500
  warmup_frames: 5000
  updates_per_batch: 125
  batch_size: 256
  replay_capacity: 160000
  depth: 3
  width: 128
  gamma: 0.9              # a short horizon learns the dense distance reward fastest
  lr_actor: 1.0e-3
  eval_every: 10000
  eval_episodes: 60
  checkpoint_every: 40000
  progress: false         # the pipeline's bar counts the frames of every run together
  variant_settings:       # each variant's own keys (variants/: InferenceSettings)
    inference:
      lr: 1.0e-3
      depth: 3            # input layer, LSTM, head (the thesis: 4 layers of 200)
      width: 100
      target_network: false  # no psi': the critics read the VAE embedding (below)
      # not the thesis's algorithm 2: the critics read the VAE embedding, as TOM's do (training
      # only); reading the inference sample they held the agent to ~60% of the NOM -> TOM gap
      critic_input: embedding
      warm_start_episodes: 10000  # random-learner episodes the inference replay starts with:
      warm_start_updates: 10000   # a short run's own episodes alone are memorised
