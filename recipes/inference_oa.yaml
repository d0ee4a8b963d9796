# Ablation (figure 5.5): the inference network reads only (observation, action).
base: inference.yaml
inference_inputs: [observation, action]
