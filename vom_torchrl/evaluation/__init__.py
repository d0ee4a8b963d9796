"""Evaluation: metrics and plots, pure functions of logs and tensors."""
