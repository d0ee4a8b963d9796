# The main job's embedded default: `vom run` loads this file first (the one place these values are
# written), then a recipe given with --config, then key=value overrides. Every key of vom_torchrl/pipeline/config.py:PipelineConfig may be set here or on the
# command line, nested keys with dots:
#   vom run speaker_listener seeds=[0,1,2,3] train.total_frames=60000 arms=[nom,tom,grover,inference]

imports: []               # your modules that register variants or learners, e.g. [my_lab.variants]
task: speaker_listener    # or name it first on the command line: vom run spread
pool: null                # null: cyclic3 for speaker_listener (3 speakers), scripted (5 members) elsewhere
seeds: [0, 1, 2]          # every arm runs with every seed; figures show mean ± 2 standard errors
out: null                 # the run folder; null: runs/TASK. Run the same command again to resume.
jobs: 2                   # jobs side by side (one process, one thread each); ray: the cluster's CPUs decide
progress: true
# where the jobs run (docs/scale-out.md), with no other change to the recipe: local | ray | slurm
executor: local
ray_address: null         # executor ray: null starts Ray here (or joins RAY_ADDRESS), auto, ray://host:port
slurm:                    # executor slurm, through submitit
  partition: null         # null: the cluster's default
  time_min: 180           # per job; a job cut off resumes from its checkpoint when the pipeline runs again
  cpus_per_job: 1
  mem_gb: null
  folder: null            # submitit's own files; null: OUT/submitit
  cluster: null           # null: SLURM; local: submitit's local executor (a laptop, the tests)

# stage 1: the opponents' trajectories against the task's near-optimal reference learner
dataset_episodes: 100     # per pool member
held_out_fraction: 0.2    # the last episodes of each member: IICR and PCA are measured on these only

# stage 2: embedding networks, trained once per run folder (vae for tom/inference, grover for grover)
opponent_model:
  steps: 600
  rounds_per_batch: 4     # algorithm 1 rounds per batch: M * (M - 1) triplets each
  lr: 1.0e-3
  beta: 0.01              # thesis: beta-VAE weight of KL(q(z) || N(0, I))
  lam: 1.0                # thesis: weight of the triplet loss (eq. 4.4)
  z_dim: 10               # thesis 5.2.2
  width: 100

# stage 3: the arms. Each is `train` below changed by its keys in pipeline/config.py:ARMS
# (random, nom, oracle_id, tom, grover, inference, inference_warm, inference_vae_critics,
# inference_oa, inference_o, inference_ar);
# `define_arms` adds arms or changes them, e.g. define_arms: {tom_slow: {variant: tom, lr_actor: 1.0e-4}}
arms: [random, nom, tom, inference]
define_arms: {}
train:                    # TrainConfig keys (recipes/nom.yaml comments them); smaller than the thesis's
  backend: vmas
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
  lr_critic: 1.0e-3
  eval_every: 10000
  eval_episodes: 60
  checkpoint_every: 40000
  progress: false         # the pipeline's bar counts the frames of every run together
  variant_settings:       # each variant's own keys (training/variants.py: InferenceSettings)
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

# stage 4: table 5.4, with every inference arm's final agent
identification_episodes: 1000
