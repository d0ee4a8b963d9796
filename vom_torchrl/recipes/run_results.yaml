# The results run for the note and the README: every task against its five-member scripted pool,
# TOM vs Grover vs inference vs NOM vs random over three seeds:
#   vom run TASK --config recipes/run_results.yaml out=runs/results/TASK
# Add the inference-input ablation (figure 5.5) with
#   arms=[random,nom,tom,grover,inference,inference_oa,inference_o,inference_ar]
# It keeps the quick start's networks (recipes/run_quick.yaml comments every key) with the schedule
# the README's tables were measured on, the quick start's until 2026-12-17: 30k frames, 10
# sub-environments, half an update per frame, the inference critics reading the inference sample.
base: run_quick.yaml
pool: scripted
arms: [random, nom, tom, grover, inference]
train:
  total_frames: 30000
  num_envs: 10
  frames_per_batch: 250
  warmup_frames: 2500
  replay_capacity: 30000
  eval_every: 2500
  checkpoint_every: 5000
  variant_settings:
    inference:
      critic_input: inference
