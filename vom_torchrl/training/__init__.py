"""The training loop shared by every variant and by pool pretraining."""
