"""Hyperparameter sweeps: Optuna asks, the vmapped trainer trains a batch of trials at once."""
