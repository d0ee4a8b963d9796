# Random: uniform actions and nothing trained; its return on the evaluation episodes is logged at
# the first and the last frame, so `vom plot` draws it as a flat line beside the learners.
#   vom train --config recipes/random.yaml task=predator_prey
base: nom.yaml
variant: random
