# vom cross-play TASK pool=NAME: a best response per pool member, each played against every member.
#   vom cross-play spread pool=thesis
# The best responses train on the quick default's schedule (recipes/run_quick.yaml, train:). Every
# other key keeps its default, commented in vom_torchrl/crossplay/config.py (CrossPlayConfig): the
# scripted pool, every member, seeds [0, 1, 2], 100 greedy episodes per cell. Any key may be changed
# here (train keys under train:) or on the command line (train.total_frames=..., members=[0,2]).
