# Opponents never met in training (docs/generalisation.md): the quick start's networks and schedule
# (recipes/run_quick.yaml comments every key), trained against the thesis's five members, then played
# against a member never met, a pool of unseen members and members that switch mid-episode:
#   vom run TASK --config recipes/run_generalisation.yaml out=runs/generalisation/TASK
#   vom run TASK --config recipes/run_generalisation.yaml holdout=K out=runs/generalisation/TASK-holdout-K
#   vom run TASK --config recipes/run_generalisation.yaml pool=many out=runs/generalisation/TASK-many
# speaker-listener and predator-prey; running the same command again resumes.
pool: thesis              # five members: overlapping speakers, or predator-prey's MADDPG teams
arms: [nom, oracle_id, tom, inference, liam]
eval_pools: [unseen]      # a speaker code, or a MADDPG team of a seed, outside every training pool
eval_switch_probs: [0.02, 0.1]  # the pool trained on, its member redrawn at each step with p
