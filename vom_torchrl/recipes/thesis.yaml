# The thesis's protocol (Papoudakis 2019, chapter 5) on its pools, for the replication report:
#   vom run TASK --config recipes/thesis.yaml out=runs/thesis/TASK
# and, for speaker-listener only, the input ablation of figure 5.5 on top:
#   vom run speaker_listener --config recipes/thesis.yaml out=runs/thesis/speaker_listener \
#     "arms=[random,nom,tom,grover,inference,inference_warm,inference_oa,inference_o,inference_ar]"
# Running the same command again resumes (every arm from its last checkpoint). Where the thesis is
# silent the choice is said on its line; docs/replication.md gives the budget per task.

pool: thesis              # overlapping speakers for speaker-listener, learned MADDPG teams elsewhere (vom pools)
# A key that the thesis fixes and that the defaults already hold is not restated (one place per
# default), but named in a comment where it belongs: seeds [0, 1, 2] (figures 5.3/5.4 show mean ±
# 2 s.e.; the thesis does not give its seed count), 20% of each member's episodes held out.

# stage 1: opponent trajectories against the task's near-optimal reference learner (thesis 5.3.2:
# "trained only on opponent trajectories that were generated against optimal or near-optimal agents")
dataset_episodes: 200     # per member (not given in the thesis)

# stage 2: the embedding networks; one VAE (and one Grover model) per learner seed, trained with
# that seed, so that table 5.3 is a mean ± 2 s.e. over three VAE seeds
opponent_model_per_seed: true
opponent_model:           # the defaults are table 5.2's: beta 0.01, lambda 1, z 10 (5.2.2), layers of 100
  steps: 2000             # not given in the thesis

# stage 3: the arms. `inference` is the thesis's arm (its replay holds the run's own episodes only);
# `inference_warm` starts its replay with 10,000 random-learner episodes, reported as its own arm
arms: [random, nom, tom, grover, inference, inference_warm]
train:
  # table 5.2's "update frequency 50" read as one gradient step per 50 collected frames (the
  # maddpg-pytorch code the thesis built on updates every steps_per_update env steps), with
  # frames collected 50 sub-environments at a time: 50 updates after every 2,500 frames (the
  # quick default's frames_per_batch); tau 0.01 for every target network, lr_critic 1e-3, gradient
  # clipping 0.5 for actor and critic, the actor regulariser 1e-3 and the actor stepped at every
  # update (algorithm 2) are table 5.2's, and the defaults of training/config.py; rewards are
  # normalised as eq. 5.1
  num_envs: 50
  updates_per_batch: 50
  total_frames: 1000000   # the budget (not given in the thesis): 20,000 updates, see docs/replication.md
  warmup_frames: 10000    # uniformly random actions first (not given in the thesis)
  batch_size: 100         # table 5.2
  replay_capacity: 1000000
  depth: 4                # table 5.2: 4 layers of 200 for actor and critics
  width: 200
  gamma: 0.99             # table 5.2
  lr_actor: 1.0e-4        # table 5.2
  variant_settings:
    inference:
      depth: 4            # table 5.2: 4 layers of 200 (input layer, LSTM, hidden layer, (loc, scale) head)
      width: 200
      target_network: true  # critics read z ~ q_psi on sampled episodes and z' ~ q_psi' (algorithm 2)
      critic_input: inference  # algorithm 2: the critics read the inference sample
      update_every: 1     # algorithm 2: the inference network updates with every policy update
      lr: 1.0e-4          # table 5.2
      grad_clip: 0.2
      batch_episodes: null  # batch 100 = 4 whole episodes of 25 steps
      warm_start_episodes: 0  # the thesis's protocol: no warm start (inference_warm adds one)
      warm_start_updates: 0
  # thesis 5.3.2: "every 2500 training steps for 100 episodes"; here every 25,000 frames (500
  # updates): every 2,500 frames would spend as many frames on evaluation as on training
  eval_every: 25000
  eval_episodes: 100
  checkpoint_every: 100000

# stage 4, by the defaults: table 5.4 (1,000 episodes, k-means on the embedding network's last-step
# embeddings) and table 5.3 against each seed's trained TOM agent (500 greedy episodes, last-step samples)
