# NOM: TD3 (Gumbel-softmax) on the learner's observation only, against a pool sampled per episode.
#   vom train --config recipes/nom.yaml task=spread backend=mpe2 seed=1
# NOM is TrainConfig's defaults: vom_torchrl/training/config.py holds every key with its default
# (the thesis's table 5.2 where it has one) and its comment, so this recipe changes nothing. The
# other recipes of `vom train` build on it (`base: nom.yaml`) and change only their wiring. Any key
# may be set here or on the command line, for example
#   variant: oracle_id      # the one line that swaps the wiring: nom | oracle_id | tom | grover | inference | liam
#   learner: discrete_sac   # the one line that swaps the loss: gumbel_td3 (thesis) | discrete_sac (TorchRL's)
#   backend: mpe2           # vmas (vectorised, the default) | mpe2 (PettingZoo)
