"""Random-subspace PPO in the jax trainer (paper Sec. II.C; Li et al. 2018's projections)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from opsrl.agents import jax_ppo
from opsrl.config import TrainConfig
from opsrl.errors import ConfigError

jax = pytest.importorskip("jax")
jnp = jax.numpy


def _proj(n_params: int, d: int, kind: str, seed: int = 0) -> tuple[object, ...]:
    return jax_ppo.make_projection(jax.random.key(seed), n_params, d, kind)


def _columns(proj: tuple[object, ...], n_params: int, d: int) -> np.ndarray:
    """The D x d matrix of the map, from its images of the unit vectors."""
    eye = jnp.eye(d, dtype=jnp.float32)
    f = jax.jit(jax.vmap(lambda e, pr: jax_ppo.project(pr, e, n_params), in_axes=(0, None)))
    return np.asarray(f(eye, proj)).T


@pytest.mark.parametrize("n", [1, 2, 8, 64, 1024])
def test_fwht_is_the_sylvester_hadamard_matrix(n: int) -> None:
    x = np.random.default_rng(n).normal(size=(3, n)).astype(np.float32)
    want = x @ scipy.linalg.hadamard(n).T
    np.testing.assert_allclose(np.asarray(jax.jit(jax_ppo.fwht)(jnp.asarray(x))), want, rtol=1e-5,
                               atol=1e-4)  # fmt: skip
    with pytest.raises(ValueError):
        jax_ppo.fwht(jnp.zeros(12))


def test_fastfood_columns_have_unit_norm_and_the_map_is_linear() -> None:
    n_params, d = 3000, 200  # L = 4096
    proj = _proj(n_params, d, "fastfood")
    assert [a.shape for a in proj] == [(4096,)] * 3
    p = _columns(proj, n_params, d)
    assert p.shape == (n_params, d)
    norms = np.linalg.norm(p, axis=0)
    assert abs(norms.mean() - 1.0) < 0.05 and norms.min() > 0.8
    # D = L: no truncation, every column exactly unit norm (||H G Pi H B e_j||^2 = L sum G^2)
    full = _columns(_proj(1024, 50, "fastfood"), 1024, 50)
    np.testing.assert_allclose(np.linalg.norm(full, axis=0), 1.0, rtol=1e-5)
    x, y = np.random.default_rng(1).normal(size=(2, d)).astype(np.float32)

    apply = jax.jit(jax_ppo.project, static_argnums=2)

    def f(v: np.ndarray) -> np.ndarray:
        return np.asarray(apply(proj, jnp.asarray(v), n_params))

    np.testing.assert_allclose(f(2.0 * x - 3.0 * y), 2.0 * f(x) - 3.0 * f(y), atol=1e-4)
    np.testing.assert_allclose(f(x), p @ x, atol=1e-4)


def test_dense_columns_are_orthonormal_and_seeded() -> None:
    (q,) = _proj(500, 60, "dense")
    q = np.asarray(q)
    np.testing.assert_allclose(q.T @ q, np.eye(60), atol=1e-5)
    np.testing.assert_array_equal(q, np.asarray(_proj(500, 60, "dense")[0]))
    assert not np.allclose(q, np.asarray(_proj(500, 60, "dense", seed=1)[0]))
    # d = D: square orthogonal, P P^T = I: every theta is theta0 + P theta_d for some theta_d
    (sq,) = _proj(40, 40, "dense")
    np.testing.assert_allclose(np.asarray(sq) @ np.asarray(sq).T, np.eye(40), atol=1e-5)


def test_projection_choice_and_limits() -> None:
    assert jax_ppo.choose_projection(4096, 256) == "dense"  # 2^20 floats: dense
    assert jax_ppo.choose_projection(4096, 257) == "fastfood"
    assert jax_ppo.choose_projection(10, 16, "fastfood") == "fastfood"  # d <= L = 16
    assert jax_ppo.fastfood_len(9220) == 16384 and jax_ppo.fastfood_len(1024) == 1024
    for d, kind in ((11, "dense"), (17, "fastfood"), (0, "auto"), (3, "sparse")):
        with pytest.raises(ConfigError):
            jax_ppo.choose_projection(10, d, kind)


def test_count_params_is_sb3s_parameter_count() -> None:
    """D counts both networks, as the torch SubspacePolicy counts its wrapped modules."""
    import gymnasium as gym
    from stable_baselines3.common.policies import ActorCriticPolicy

    for obs_dim, modes, arch in ((7, 3, (64, 64)), (4, 2, (16,))):
        pol = ActorCriticPolicy(gym.spaces.Box(-1, 1, (obs_dim,)), gym.spaces.Discrete(modes),
                                lambda _: 1e-3, net_arch=list(arch))  # fmt: skip
        n = sum(p.numel() for p in pol.parameters())
        assert jax_ppo.count_params(obs_dim, modes, arch) == n
        params = jax_ppo.init_params(jax.random.key(0), obs_dim, modes, arch)
        assert jax_ppo.flatten_params(params).shape == (n,)


def _least_squares(kind: str, n_params: int, d: int, rank: int, steps: int = 3000) -> float:
    """min ||A theta - b||^2 (A: rank x D) through theta0 + P theta_d and the trainer's Adam."""
    rng = np.random.default_rng(0)
    a = jnp.asarray(rng.normal(size=(rank, n_params)) / np.sqrt(n_params), jnp.float32)
    b = jnp.asarray(rng.normal(size=rank), jnp.float32)
    sub = jax_ppo.Subspace(d, kind, n_params)
    layout = [("theta", (n_params,))]
    s = sub.start(jax.random.key(3), {"theta": jnp.asarray(rng.normal(size=n_params) * 0.3)})

    def loss(p: dict[str, object]) -> object:
        theta = sub.expand(s, p["theta_d"], layout)["theta"]
        return jnp.mean((a @ theta - b) ** 2)

    def step(c: tuple[object, object], _: object) -> tuple[object, None]:
        g = jax.grad(loss)(c[0])
        new, opt, _ = jax_ppo.adam_update(g, c[1], c[0], 0.02, 1e9)
        return (new, opt), None

    p0 = {"theta_d": s.theta_d}
    (p, _), _ = jax.lax.scan(step, (p0, jax_ppo.adam_init(p0)), None, length=steps)
    got = float(loss(p))
    # independent bound: the exact least-squares residual over the subspace (numpy lstsq)
    ap = np.asarray(a, np.float64) @ _columns(s.proj, n_params, d).astype(np.float64)
    r = np.asarray(b, np.float64) - np.asarray(a, np.float64) @ np.asarray(s.theta0, np.float64)
    best = float(np.mean((ap @ np.linalg.lstsq(ap, r, rcond=None)[0] - r) ** 2))
    assert got >= best - 1e-5
    return got


@pytest.mark.parametrize("kind", ["dense", "fastfood"])
def test_subspace_recovers_the_solution_only_when_d_reaches_the_rank(kind: str) -> None:
    """The solutions of a rank-r system form a (D - r)-dim affine set: a random d-dim affine
    subspace meets it iff d >= r (generically), so d_int = r."""
    rank = 12
    assert _least_squares(kind, 200, rank + 8, rank) < 1e-6
    assert _least_squares(kind, 200, rank - 4, rank) > 0.05


def test_subspace_training_moves_only_theta_d_from_the_seeds_own_init() -> None:
    """Fastfood here; the dense projection through train_members below."""
    kind = "fastfood"
    cfg = TrainConfig(timesteps=2 * 4 * 16, n_envs=4, n_steps=16, n_minibatches=2, n_epochs=2)
    env, shield = jax_ppo.make_env(cfg)
    n_params = jax_ppo.count_params(env.obs_dim, env.n_modes, cfg.net_arch)
    sub = jax_ppo.Subspace.of(30, kind, env.obs_dim, env.n_modes, cfg.net_arch)
    parts = jax_ppo.make_parts(cfg, env, shield, subspace=sub)
    full = jax.jit(jax_ppo.make_parts(cfg, env, shield).init)(jax.random.key(5, impl="rbg"))
    r = jax.jit(parts.init)(jax.random.key(5, impl="rbg"))
    update = jax.jit(parts.update)
    # theta0 is the full network's init of the same seed; theta_d starts at zero
    np.testing.assert_array_equal(r.sub.theta0, jax_ppo.flatten_params(full.params))
    assert float(jnp.abs(r.sub.theta_d).sum()) == 0.0
    assert list(r.opt.mu) == ["theta_d"] and r.opt.mu["theta_d"].shape == (30,)
    for _ in range(2):
        r, _m = update(r)
    assert float(jnp.abs(r.sub.theta_d).sum()) > 0  # it learnt something
    flat = np.asarray(jax_ppo.flatten_params(r.params))
    want = np.asarray(r.sub.theta0) + _columns(r.sub.proj, n_params, 30) @ np.asarray(r.sub.theta_d)
    np.testing.assert_allclose(flat, want, atol=1e-5)


def test_train_members_saves_the_materialised_params(tmp_path: Path) -> None:
    """policy.safetensors = theta0 + P theta_d of each seed; results.json names d, D, P."""
    from opsrl.agents.jax_policy import load_policy_params

    cfg = TrainConfig(timesteps=4 * 16, n_envs=4, n_steps=16, n_minibatches=2, n_epochs=1)
    res = jax_ppo.train(cfg, tmp_path / "run", seeds=[0, 3], progress=False, subspace_dim=25,
                        projection="dense")  # fmt: skip
    env, _ = jax_ppo.make_env(cfg)
    n_params = jax_ppo.count_params(env.obs_dim, env.n_modes, cfg.net_arch)
    assert res["subspace"]["d"] == 25 and res["subspace"]["D"] == n_params
    assert res["subspace"]["projection"] == "dense"
    stored = json.loads((tmp_path / "run" / "results.json").read_text())
    assert stored["subspace"] == res["subspace"]
    member = json.loads((tmp_path / "run" / "seed_3" / "results.json").read_text())
    assert member["subspace"] == res["subspace"]  # each member's record names it too
    init = jax_ppo.make_parts(cfg, env).init
    for seed in (0, 3):
        key = jax.random.key(seed, impl="rbg")
        theta0 = np.asarray(jax_ppo.flatten_params(init(key).params))
        (p,) = jax_ppo.make_projection(jax_ppo.jax_fold(key), n_params, 25, "dense")
        p = np.asarray(p)
        saved = load_policy_params(tmp_path / "run" / f"seed_{seed}" / jax_ppo.POLICY_FILE)
        delta = np.asarray(jax_ppo.flatten_params(saved)) - theta0
        assert np.abs(delta).max() > 0
        np.testing.assert_allclose(p @ (p.T @ delta), delta, atol=1e-5)  # inside span(P)
    _, pol = jax_ppo.load_run(tmp_path / "run" / "seed_3")  # loads as any jax policy
    obs = np.zeros((2, env.obs_dim), np.float32)
    assert pol.act(obs, np.zeros(2, np.int64)).shape == (2,)
