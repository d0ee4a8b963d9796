# vom cross-play TASK pool=NAME: a best response per pool member, each played against every member.
#   vom cross-play spread pool=thesis
# The best responses train on the quick default's schedule (recipes/run_quick.yaml, train:);
# any of its keys may be changed here under train: or on the command line (train.total_frames=...).

imports: []
task: speaker_listener
pool: scripted            # a shipped pool name or a manifest path (vom pools)
members: null             # the members to train best responses to; null: every member
seeds: [0, 1, 2]          # best-response seeds; each cell is a mean ± 2 s.e. over them
episodes: 100             # greedy episodes per (best response, member) cell
out: null                 # default runs/cross_play/TASK-POOL
jobs: 2                   # training jobs side by side
progress: true
executor: local           # local | ray | slurm (docs/scale-out.md)
ray_address: null
train:
  variant: nom            # a best response is NOM's learner; it reads no context
