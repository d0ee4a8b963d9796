# Ablation (figure 5.5): the inference network reads only (action, reward).
base: inference.yaml
inference_inputs: [action, reward]
