# NOM: TD3 (Gumbel-softmax) on the learner's observation only, against a pool sampled per episode.
#   vom train --config recipes/nom.yaml task=spread backend=mpe2 seed=1
# Every key of vom_torchrl/training/config.py:TrainConfig may be set here or on the command line.

imports: []               # your modules that register variants or learners, e.g. [my_lab.variants]
variant: nom              # the one line that swaps the wiring: nom | oracle_id
learner: gumbel_td3       # the one line that swaps the loss: gumbel_td3 (thesis) | discrete_sac (TorchRL's, one head)
task: speaker_listener    # speaker_listener | double_speaker_listener | predator_prey | spread
backend: vmas             # vmas (vectorised) | mpe2 (PettingZoo)
pool: scripted            # a shipped pool name or a pool manifest path
switch_prob: 0.0          # each sub-env redraws its opponent at every step with this probability
seed: 0

# collection: a batch of frames_per_batch frames over num_envs sub-environments
num_envs: 10
total_frames: 150000
time_limit_s: null        # or seconds of training (evaluation left out): the run ends at the first batch past it
frames_per_batch: 250
warmup_frames: 2500       # uniformly random actions before the first update

# updates after every batch; the update ratio is updates_per_batch / frames_per_batch
updates_per_batch: 250   # one update per frame
batch_size: 100           # thesis table 5.2
replay_capacity: 150000
actor_update_every: 1     # TD3's delayed actor; the thesis updates the actor every time

# TD3, thesis table 5.2
gamma: 0.99
tau: 0.01
lr_actor: 1.0e-4
lr_critic: 1.0e-3
depth: 4                  # linear layers per network
width: 200
grad_clip: 0.5            # max gradient norm, per optimiser
logit_regularization: 1.0e-3
normalize_rewards: true   # eq. 5.1
gumbel_temperature: 1.0   # the actor's Gumbel-softmax temperature (the thesis samples at 1)
gumbel_temperature_end: null  # or a temperature reached linearly after gumbel_anneal_frames frames
gumbel_anneal_frames: 0

# greedy evaluation over eval_episodes episodes spread evenly over the pool (thesis: 2500, 100)
eval_every: 2500
eval_episodes: 100

checkpoint_every: 10000   # frames; a killed run resumes from here with `vom train --resume`
run_dir: null             # default runs/TASK-VARIANT-BACKEND-sSEED
wandb: false              # offline wandb run in run_dir (needs the wandb extra)
threads: 1
compile: false            # the policy's loss through torch.compile: 10-20% slower on the 2-core CPU measured
progress: true
