"""Agents: policies, PPO training (run directories), the timeline GA and evaluation."""
