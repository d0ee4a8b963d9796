# The tour (`vom tour --config recipes/tour.yaml`): a uniformly random learner against every member
# of a pool, on every task and backend. Its defaults are TourConfig's (vom_torchrl/tour.py), so this
# file changes nothing; set a key here or on the command line:
#   vom tour --config recipes/tour.yaml episodes_per_opponent=2 backends=[mpe2]
# The keys, with their defaults:
#   tasks: [speaker_listener, double_speaker_listener, predator_prey, spread]  # from `vom tasks`
#   backends: [mpe2, vmas]     # vmas needs the optional extra: pip install 'vom-torchrl[vmas]'
#   pool: scripted             # a shipped pool name (`vom pools`) or the path of a pool manifest (.json)
#   episodes_per_opponent: 8   # all members are played side by side in one batched env
#   seed: 0                    # the simulators, the opponent schedule and the random learner
#   output_dir: null           # where to write tour_returns.csv and tour_returns.md (null: print only)
