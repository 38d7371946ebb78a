"""Learning sanity in stable-baselines3's style: PPO must solve a task that is trivial to
solve (a contextual bandit), through opsrl's batched VecEnv.

The tiny task with a free battery (``science_cost_wh=0``): science pays +1/n when a target is
in view (observed bit 1) and -1/n when not, charging pays 0. The optimal deterministic policy
is therefore "science iff the bit is 1", whatever the charge.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3 import PPO

from opsrl.envs.core import BatchCore
from opsrl.envs.vector import OpsSB3VecEnv

# registered by tests/conformance/conftest.py
TASK = "battery"


def test_ppo_learns_the_observed_bit():
    torch.manual_seed(0)
    core = BatchCore(TASK, 8, science_cost_wh=0.0, n_decisions=16)
    venv = OpsSB3VecEnv(core)
    venv.seed(0)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=64,
        batch_size=128,
        n_epochs=4,
        learning_rate=3e-3,
        gamma=0.9,
        ent_coef=0.0,
        policy_kwargs={"net_arch": [16, 16]},
        seed=0,
        device="cpu",
    )
    model.learn(6_144)
    charge = np.linspace(0.0, 1.0, 101, dtype=np.float32)
    bits = np.repeat(np.array([0.0, 1.0], dtype=np.float32), len(charge))
    obs = np.column_stack([np.tile(charge, 2), bits])
    action, _ = model.predict(obs, deterministic=True)
    right = action == np.where(bits > 0.5, 0, 1)  # 0 science, 1 charge
    assert right.mean() >= 0.95, f"{right.mean():.0%} of states right"
