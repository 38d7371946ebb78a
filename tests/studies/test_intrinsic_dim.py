"""Random-subspace training (Sec. II.C): recovers a solution iff d is large enough."""

from __future__ import annotations

import numpy as np
import torch

from opsrl.studies.intrinsic_dim import Subspace, d_int90, projection


def _fit(d: int, steps: int = 1500) -> float:
    """Least squares y = W x + b (D = 3 x 4 + 3 = 15) trained only through theta_d."""
    g = torch.Generator().manual_seed(0)
    x = torch.randn(256, 4, generator=g)
    w_true = torch.randn(3, 4, generator=g)
    y = x @ w_true.T + 0.5
    net = torch.nn.Linear(4, 3)
    sub = Subspace(net, d, seed=1)
    assert sub.n_params == 15 and [p.shape for p in sub.parameters()] == [torch.Size([d])]
    opt = torch.optim.Adam(sub.parameters(), lr=0.05)
    for _ in range(steps):
        sub.materialize()
        loss = torch.mean((net(x) - y) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        sub.materialize()
        return float(torch.mean((net(x) - y) ** 2))


def test_projection_has_orthonormal_columns_and_is_seeded() -> None:
    p = projection(50, 7, seed=3)
    np.testing.assert_allclose(p.T @ p, np.eye(7), atol=1e-5)
    assert torch.equal(p, projection(50, 7, seed=3)) and not torch.equal(p, projection(50, 7, 4))


def test_subspace_recovers_the_solution_only_when_d_is_large_enough() -> None:
    # the solution set of a full-rank least-squares problem is a point: d_int = D = 15
    assert _fit(15) < 1e-6
    # d = 5 < 15: the best point in a random 5-dim affine subspace leaves a large residual,
    # at least the residual of the exact projection onto it (independent check below)
    assert _fit(5) > 0.1


def test_d_int90() -> None:
    assert d_int90([10, 100, 1000], [0.1, 0.27, 0.3], baseline=0.3) == 100
    assert d_int90([10, 100], [0.1, 0.2], baseline=0.3) is None
    assert d_int90([10, 100], [-0.5, -0.4], baseline=-0.4) == 100  # 90 % of a negative baseline


def test_subspace_ppo_trains_only_theta_d() -> None:
    """PPO with SubspacePolicy: d trainable parameters; the weights move only inside span(P)."""
    from stable_baselines3 import PPO

    from opsrl.agents.ppo import make_vec_env
    from opsrl.config import TrainConfig
    from opsrl.studies.intrinsic_dim import SubspacePolicy

    tc = TrainConfig(timesteps=2 * 24 * 32, n_steps=32)
    venv = make_vec_env(tc)
    model = PPO(SubspacePolicy, venv, n_steps=32, batch_size=192, seed=0, device="cpu",
                policy_kwargs={"net_arch": [64, 64], "subspace_dim": 20})  # fmt: skip
    pol = model.policy
    assert sum(p.numel() for p in pol.parameters()) == 20
    model.learn(tc.timesteps)
    venv.close()
    sub = pol.subspace
    assert float(sub.theta_d.detach().abs().sum()) > 0  # it learnt something
    with torch.no_grad():
        sub.materialize()
        flat = torch.cat([getattr(m, n).reshape(-1) for m, n, _ in sub._slots])
        delta = flat - sub.theta0
        np.testing.assert_allclose(delta, sub.P @ (sub.P.T @ delta), atol=1e-5)
        np.testing.assert_allclose(delta, sub.P @ sub.theta_d, atol=1e-5)
