"""Stage 2's opponent models: the embedding networks trained on a dataset of opponent episodes.

``kinds`` holds the registry of what ``OpponentModelConfig.kind`` picks (the thesis's VAE,
Grover et al.'s point embedding, or a user's), ``config`` the stage's settings, ``train`` the
training on algorithm 1's triplet batches with the held-out IICR, and ``store`` the safetensors +
JSON files a variant loads.
"""
