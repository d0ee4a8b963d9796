# The loss swapped in one line: TorchRL's DiscreteSACLoss instead of the thesis's Gumbel-softmax TD3,
# everything else as recipes/nom.yaml (single-head tasks: speaker_listener, predator_prey, spread).
#   vom train --config recipes/discrete_sac.yaml variant=oracle_id pool=cyclic3
base: nom.yaml
learner: discrete_sac
