# Grover et al. 2018: TOM with a point embedding trained by imitation and the triplet loss.
base: tom.yaml
variant: grover           # opponent_model must be of the grover kind
