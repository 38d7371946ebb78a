"""Environments: the batched core, Gymnasium and stable-baselines3 adapters, shield integration."""
