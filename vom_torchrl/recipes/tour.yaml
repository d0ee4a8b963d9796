# The tour (`vom tour --config recipes/tour.yaml`): a uniformly random learner against every member
# of a pool, on every task and backend. Any key can also be overridden on the command line:
#   vom tour --config recipes/tour.yaml episodes_per_opponent=2 backends=[mpe2]

# Tasks from `vom tasks`.
tasks: [speaker_listener, double_speaker_listener, predator_prey, spread]
# mpe2 (PettingZoo) and/or vmas (needs the optional extra: pip install 'vom-torchrl[vmas]').
backends: [mpe2, vmas]
# A shipped pool name (`vom pools`) or the path of a pool manifest (.json).
pool: scripted
# Episodes against each member; all members are played side by side in one batched env.
episodes_per_opponent: 8
# Seeds the simulators, the opponent schedule and the random learner.
seed: 0
# Where to write tour_returns.csv and tour_returns.md (null: print only).
output_dir: null
