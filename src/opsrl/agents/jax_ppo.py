"""PPO in one jitted JAX program: rollouts in ``lax.scan``, batched environments, jitted update.

The same algorithm as :mod:`opsrl.agents.ppo` (stable-baselines3's PPO, the PPO2 update the
paper used, Sec. II.A and Table 3) with the same :class:`~opsrl.config.TrainConfig`, but no
Python runs per environment step or per minibatch (PureJaxRL's ``make_train(config) ->
train(rng)`` shape, :func:`make_train`). Reproduced from stable-baselines3 2.9:

* networks: separate policy and value MLPs (``net_arch`` hidden layers each, tanh), float32,
  orthogonal initialisation with gain sqrt(2) on hidden layers, 0.01 on the policy head and
  1 on the value head, zero biases (``ActorCriticPolicy(ortho_init=True)``);
* rollouts of ``n_steps`` x ``n_envs`` with same-step auto-reset; on truncation (episode
  length ``n_decisions``) the reward is bootstrapped with gamma V(final observation);
* GAE(gamma, lambda); per minibatch normalised advantages (unbiased std + 1e-8), clipped
  surrogate (Eq. 3), unclipped value loss (MSE, coefficient ``vf_coef``), entropy bonus
  ``ent_coef`` (Eq. 4); ``n_epochs`` epochs over a fresh permutation split into
  ``n_minibatches``; global gradient-norm clipping to ``max_grad_norm`` (torch's
  ``clip_grad_norm_``: coef = max / (norm + 1e-6)); Adam (torch's: betas 0.9/0.999, eps 1e-5,
  bias-corrected) at ``learning_rate``; deterministic evaluation takes the arg-max mode.

Library choice: the issue suggests rejax / flax / optax; none is installed in the pinned
environment, and helpers may not install packages. The network (two small MLPs) and Adam with
global-norm clipping are a few lines of jax.numpy each, written here and tested against
hand-computed values; ``optax==0.2.8`` (``optax.chain(optax.clip_by_global_norm(0.5),
optax.adam(2.5e-4, eps=1e-5))``) would replace :func:`adam_update` once it is pinned.

Many members train as one program (:func:`train`, ``--seeds 0-4 [--grid ent_coef=0,0.1]``;
:func:`train_members` for any list of configs that :func:`check_members` accepts): members
are seeds x settings of the :data:`HYPER_FIELDS` (gamma, GAE lambda, clip, entropy and value
coefficients, learning rate, max grad norm, intervention penalty), which enter as traced
per-member float32 values where they differ (:class:`Hyper`); fields that change shapes
(:data:`SHAPE_FIELDS`: n_steps, n_envs, minibatches, epochs, net_arch, timesteps) or the
environment stay one per program. The environments of all members step as one batch
(``vmap``); the gradient steps run member after member inside the same program (``lax.map``;
vmapped 64x64 MLPs were 2x slower on XLA:CPU). Environment randomness comes from
``jax.random`` (:mod:`.jax_envs`, XLA's ``rbg`` generator, seed s -> key(s)): the episodes of
a jax-trained seed differ from those of the SB3 trainer with the same seed. ``rbg`` bits drawn
under ``vmap`` are not those drawn for the same key alone, so the random draws run member by
member (:func:`per_member`): a member trains exactly as its config alone would (bit for bit
without a grid; to float32 rounding of the traced hyperparameters with one), whatever else
shares its program.

A run directory (:func:`train`) holds ``config.yaml`` (``trainer: jax``), ``status.json``,
``results.json`` (per member and overall) and, per member, ``policy.safetensors`` (plain
float32 arrays, never pickled) and ``metrics.csv``; with several members each one is in
``seed_<s>/`` (seeds only) or ``member_<k>/`` (a grid; its ``config.yaml`` and
``results.json`` name its settings), a run directory of its own. :class:`JaxMLPPolicy`
loads it as a Policy for :mod:`opsrl.agents.evaluate` (``opsrl evaluate --run DIR``).
It also holds ``members.json`` (the members' configs) and ``checkpoint.safetensors``, the whole
training state of every member (:mod:`.jax_checkpoint`), written every ``checkpoint_every``
timesteps, at the end and on Ctrl-C / SIGTERM: ``opsrl train --resume DIR [--timesteps N]``
(``train_members(stored_members(DIR, N), DIR, resume=True)``) continues it, bit for bit the
run that was never stopped.

Random-subspace PPO (paper Sec. II.C, the intrinsic dimension of Sec. V.D; Li et al. 2018):
``train(..., subspace_dim=d, projection=...)`` trains d numbers per member, ``theta = theta0 +
P theta_d`` (:class:`Subspace`; P dense with orthonormal columns, or the O(D) fastfood
transform, :func:`project`); Adam and gradient clipping act on theta_d alone, as SB3 with the
torch ``SubspacePolicy`` of :mod:`opsrl.studies.intrinsic_dim` (whose only parameter is theta_d).
"""

from __future__ import annotations

import shutil
import signal
import time
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from opsrl.agents import jax_checkpoint, rundir
from opsrl.agents.interrupt import Interrupted, Signals
from opsrl.agents.jax_envs import JaxEnv, JaxShield, make_jax_env
from opsrl.agents.jax_policy import (
    POLICY_FILE,
    JaxMLPPolicy,
    Params,
    _jax,
    init_params,
    load_policy_params,
    load_run,
    policy_layers,
    policy_logits,
    save_policy,
    value,
)
from opsrl.agents.subspace import (  # one subspace implementation (paper Sec. II.C)
    DENSE_MAX,
    PROJECTIONS,
    Subspace,
    SubState,
    _flat_layout,
    _net_layout,
    choose_projection,
    count_params,
    fastfood_len,
    flatten_params,
    fwht,
    jax_fold,
    make_projection,
    project,
    unflatten_params,
)
from opsrl.config import TrainConfig
from opsrl.envs.core import resolve_params
from opsrl.tasks.base import ConfigError, get_task

__all__ = [  # the subspace names are opsrl.agents.subspace's, re-exported
    "DENSE_MAX",
    "HYPER_FIELDS",
    "POLICY_FILE",
    "PROJECTIONS",
    "SHAPE_FIELDS",
    "Hyper",
    "JaxMLPPolicy",
    "SubState",
    "Subspace",
    "_flat_layout",
    "check_members",
    "choose_projection",
    "count_params",
    "expand_grid",
    "fastfood_len",
    "flatten_params",
    "fwht",
    "init_params",
    "jax_fold",
    "load_policy_params",
    "load_run",
    "make_parts",
    "make_projection",
    "make_train",
    "policy_logits",
    "project",
    "save_policy",
    "train",
    "train_members",
    "unflatten_params",
    "value",
]


# -- Adam with global-norm clipping (torch semantics) --------------------------------------------
class AdamState(NamedTuple):
    count: Any
    mu: Params
    nu: Params


def adam_init(params: Params) -> AdamState:
    _, jnp = _jax()
    zeros = {k: jnp.zeros_like(v) for k, v in params.items()}
    return AdamState(jnp.zeros((), jnp.int32), zeros, dict(zeros))


def adam_update(
    grads: Params, state: AdamState, params: Params, lr: float, max_grad_norm: float
) -> tuple[Params, AdamState, Any]:
    """clip_grad_norm_(max_grad_norm) then torch.optim.Adam(lr, betas (0.9, 0.999), eps 1e-5).

    Returns (new params, new state, gradient norm before clipping).
    """
    _, jnp = _jax()
    b1, b2, eps = 0.9, 0.999, 1e-5
    norm = jnp.sqrt(sum(jnp.sum(g * g) for g in grads.values()))
    coef = jnp.minimum(1.0, max_grad_norm / (norm + 1e-6))
    t = state.count + 1
    bc1 = 1.0 - b1 ** t.astype(jnp.float32)
    bc2 = 1.0 - b2 ** t.astype(jnp.float32)
    mu, nu, new = {}, {}, {}
    for k, g in grads.items():
        g = g * coef
        mu[k] = b1 * state.mu[k] + (1.0 - b1) * g
        nu[k] = b2 * state.nu[k] + (1.0 - b2) * g * g
        denom = jnp.sqrt(nu[k]) / jnp.sqrt(bc2) + eps
        new[k] = params[k] - (lr / bc1) * mu[k] / denom
    return new, AdamState(t, mu, nu), norm


# -- the training program ---------------------------------------------------------------
def gae(values: Any, rewards: Any, dones: Any, last_value: Any, gamma: float, lam: float) -> Any:
    """GAE(gamma, lambda) advantages (T, N), as SB3's RolloutBuffer computes them.

    ``dones[t]`` ends the episode after step t (no bootstrap through it); ``last_value`` is V
    of the next observation.
    """
    jax, jnp = _jax()

    def step(carry: tuple[Any, Any], x: tuple[Any, ...]) -> tuple[Any, Any]:
        adv, next_v = carry
        v_t, r_t, d_t = x
        nnt = 1.0 - d_t.astype(values.dtype)
        delta = r_t + gamma * next_v * nnt - v_t
        adv = delta + gamma * lam * nnt * adv
        return (adv, v_t), adv

    init = (jnp.zeros_like(last_value), last_value)
    return jax.lax.scan(step, init, (values, rewards, dones), reverse=True)[1]


def permutation(key: Any, n: int) -> Any:
    """``jax.random.permutation(key, n)``, the same integers, by a 4x faster sort on XLA:CPU.

    jax sorts ``arange(n)`` by fresh random 32-bit keys (stable, ``ceil(3 ln n / ln
    (2^32 - 1))`` rounds: one up to n = 1625). Here each round sorts one uint64 array of
    ``bits << 32 | index`` (distinct, so the order is the stable one) instead of a key-value
    pair: 0.06 instead of 0.25 ms for n = 1536, four times per PPO update (issue 11).
    """
    jax, jnp = _jax()
    rounds = int(np.ceil(3 * np.log(max(1, n)) / np.log(np.iinfo(np.uint32).max)))
    x = jnp.arange(n)
    index = jnp.arange(n, dtype=jnp.uint64)
    for _ in range(rounds):
        key, sub = jax.random.split(key)
        bits = jax.random.bits(sub, (n,), jnp.uint32)
        order = jax.lax.sort((bits.astype(jnp.uint64) << 32) | index) & 0xFFFFFFFF
        x = x[order.astype(jnp.int32)]
    return x


def per_member(f: Callable[..., Any]) -> Callable[..., Any]:
    """``f`` evaluated member by member under ``vmap`` (a ``lax.map`` loop), not batched.

    For the random draws: XLA's ``rbg`` bits drawn under ``vmap`` differ from those drawn
    for the same key alone, so a member's (seed's) stream would depend on which other
    members share its program. Wrapped, every member draws exactly what it draws alone.
    """
    jax, jnp = _jax()
    g = jax.custom_batching.custom_vmap(f)

    @g.def_vmap
    def rule(axis_size: int, in_batched: Any, *args: Any) -> tuple[Any, Any]:
        if axis_size == 1:  # one member: no loop (the draws of one key batched are its own)
            one = jax.tree_util.tree_map(
                lambda b, a: a[0] if b else a, list(in_batched), list(args)
            )
            out = jax.tree_util.tree_map(lambda a: a[None], g(*one))
            return out, jax.tree_util.tree_map(lambda _: True, out)
        args = jax.tree_util.tree_map(
            lambda b, a: a if b else jnp.broadcast_to(a, (axis_size, *jnp.shape(a))),
            list(in_batched),
            list(args),
        )
        out = jax.lax.map(lambda xs: g(*xs), tuple(args))
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return g


class EnvCarry(NamedTuple):
    state: Any
    obs: Any
    t: Any
    ep_return: Any


class Hyper(NamedTuple):
    """The hyperparameters that enter the program as numbers, not shapes (:data:`HYPER_FIELDS`).

    Python floats (one setting: folded into the compiled program as constants, as before
    grids existed) or float32 arrays (one value per member of a grid, traced).
    """

    gamma: Any
    gae_lambda: Any
    clip_range: Any
    ent_coef: Any
    vf_coef: Any
    learning_rate: Any
    max_grad_norm: Any
    intervention_penalty: Any


HYPER_FIELDS: tuple[str, ...] = Hyper._fields
"""TrainConfig fields that may differ between the members of one program (a grid)."""


def hyper_of(cfg: TrainConfig) -> Hyper:
    """The config's :class:`Hyper` as Python floats (compile-time constants)."""
    return Hyper(*(float(getattr(cfg, f)) for f in HYPER_FIELDS))


class Runner(NamedTuple):
    params: Params
    opt: AdamState
    env: EnvCarry
    key: Any
    hp: Hyper | None = None  # traced per-member hyperparameters (None: the config's constants)
    sub: SubState | None = None  # random-subspace training: params = theta0 + P theta_d


def _make_env_step(
    cfg: TrainConfig, env: JaxEnv, shield: JaxShield | None
) -> Callable[[Params, Hyper, EnvCarry, Any], tuple[EnvCarry, tuple[Any, ...]]]:
    """One batched environment step of the policy behind the optional shield, with reset."""
    jax, jnp = _jax()
    n = cfg.n_envs

    @per_member
    def draw(key: Any, logits: Any) -> tuple[Any, Any, Any]:
        """The step's random draws: action sample, sensor noise, and the key of the resets."""
        k_act, k_noise, k_reset = jax.random.split(key, 3)
        action = jax.random.categorical(k_act, logits)
        return action, env.noise(k_noise, n), k_reset

    @per_member
    def fresh_ics(key: Any, done: Any) -> tuple[Any, Any]:
        """Initial conditions for the environments that reset, drawn only when one does.

        Most steps reset none (episodes run ``max_steps`` decisions); their reset key's draws
        are skipped, which changes no other draw (each has its own key).
        """

        def none(k: Any) -> Any:
            shapes = jax.eval_shape(lambda kk: env.sample(kk, n), k)
            return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

        return jax.lax.cond(jnp.any(done), lambda k: env.sample(k, n), none, key)

    def env_step(
        params: Params, h: Hyper, c: EnvCarry, key: Any
    ) -> tuple[EnvCarry, tuple[Any, ...]]:
        penalty = h.intervention_penalty if shield is not None else 0.0
        logits = policy_logits(params, c.obs)
        logp_all = jax.nn.log_softmax(logits)
        action, noise, k_reset = draw(key, logits)
        logp = jnp.take_along_axis(logp_all, action[:, None], axis=1)[:, 0]
        modes = action
        intervened = jnp.zeros(n, bool)
        disallowed = jnp.zeros(n, bool)
        if shield is not None:  # post-posed shield on the current state (paper Fig. 2)
            summ = env.summary(c.state)
            modes, intervened = shield.filter(summ, action)
            q = shield.classify(summ)  # a mode the shield disallows, run where it allows one:
            disallowed = ~shield.allowed[q, modes] & shield.allowed[q].any(axis=-1)
        new, obs, reward, failure = env.step(c.state, modes, noise)
        reward = reward.astype(jnp.float32) - penalty * intervened
        t = c.t + 1
        term = failure > 0
        trunc = (t >= env.max_steps) & ~term
        done = term | trunc
        ep_return = c.ep_return + reward
        fresh, fresh_obs = fresh_ics(k_reset, done)
        state = jax.tree_util.tree_map(
            lambda f, x: jnp.where(done.reshape(-1, *([1] * (x.ndim - 1))), f, x), fresh, new
        )
        carry = EnvCarry(
            state,
            jnp.where(done[:, None], fresh_obs, obs),
            jnp.where(done, 0, t),
            jnp.where(done, 0.0, ep_return),
        )
        ep_ret = jnp.where(done, ep_return, 0.0)
        out = (c.obs, action, logp, reward, done, trunc, obs, ep_ret, intervened, disallowed)
        return carry, out

    return env_step


def _ppo_loss(h: Hyper, params: Params, b: tuple[Any, ...]) -> tuple[Any, tuple[Any, ...]]:
    """PPO2's loss on one minibatch (paper Eq. 4): clipped surrogate, value, entropy."""
    jax, jnp = _jax()
    obs, action, old_logp, adv, ret = b
    logp_all = jax.nn.log_softmax(policy_logits(params, obs))
    # log pi(action) as a one-hot sum, the same numbers as take_along_axis (adds zeros), but
    # its gradient is a product, not the scatter (a serial loop on XLA:CPU) of a gather's
    one_hot = jax.nn.one_hot(action, logp_all.shape[-1], dtype=logp_all.dtype)
    logp = jnp.sum(logp_all * one_hot, axis=-1)
    entropy = -jnp.sum(jnp.exp(logp_all) * logp_all, axis=-1)
    adv = (adv - adv.mean()) / (jnp.std(adv, ddof=1) + 1e-8)
    ratio = jnp.exp(logp - old_logp)
    clipped = jnp.clip(ratio, 1.0 - h.clip_range, 1.0 + h.clip_range)
    pg = -jnp.mean(jnp.minimum(adv * ratio, adv * clipped))
    v_loss = jnp.mean((ret - value(params, obs)) ** 2)
    ent = jnp.mean(entropy)
    loss = pg - h.ent_coef * ent + h.vf_coef * v_loss
    clip_frac = jnp.mean((jnp.abs(ratio - 1.0) > h.clip_range).astype(jnp.float32))
    approx_kl = jnp.mean((ratio - 1.0) - (logp - old_logp))
    return loss, (pg, v_loss, ent, clip_frac, approx_kl)


def _start(
    subspace: Subspace | None, member: Any, params: Params
) -> tuple[AdamState, SubState | None]:
    """Adam's state of the trained numbers and the SubState (P from fold_in(member key))."""
    if subspace is None:
        return adam_init(params), None
    sub = subspace.start(member, params)
    return adam_init({"theta_d": sub.theta_d}), sub


def _trained_loss(
    h: Hyper, r: Runner, subspace: Subspace | None, layout: Any
) -> tuple[Params, Callable[[Params, Any], Any]]:
    """The trained numbers and their minibatch loss: the network's, or theta_d's through P."""
    if subspace is None or r.sub is None:
        return r.params, partial(_ppo_loss, h)
    sub = r.sub

    def loss(p: Params, b: tuple[Any, ...]) -> tuple[Any, tuple[Any, ...]]:
        return _ppo_loss(h, subspace.expand(sub, p["theta_d"], layout), b)

    return {"theta_d": sub.theta_d}, loss


def _materialise(
    trained: Params, r: Runner, subspace: Subspace | None, layout: Any
) -> tuple[Params, SubState | None]:
    """(network parameters, SubState) after an update: ``theta0 + P theta_d`` in a subspace."""
    if subspace is None or r.sub is None:
        return trained, r.sub
    sub = r.sub._replace(theta_d=trained["theta_d"])
    return subspace.expand(sub, sub.theta_d, layout), sub


def make_parts(
    cfg: TrainConfig,
    env: JaxEnv,
    shield: JaxShield | None = None,
    *,
    traced: bool = False,
    subspace: Subspace | None = None,
) -> Parts:
    """The traceable pieces of training: ``init``, ``update`` and ``update_seeds``.

    ``init(key) -> Runner``; ``update(Runner) -> (Runner, metrics)``: one rollout plus one
    PPO update of ``n_epochs`` x ``n_minibatches`` gradient steps; ``update_seeds``: the same
    for a Runner stacked over members (seeds x settings). No Python runs per step or
    minibatch. ``traced``: the :data:`HYPER_FIELDS` come from ``Runner.hp`` (set it after
    ``init``; one value per member), not from ``cfg``. ``subspace``: only ``Runner.sub.theta_d``
    trains (its gradient flows through P); ``Runner.params`` = theta0 + P theta_d after updates.
    """
    jax, jnp = _jax()
    n, t_len = cfg.n_envs, cfg.n_steps
    batch = n * t_len
    mb = batch // cfg.n_minibatches

    def init(member: Any) -> Runner:
        k_net, k_env, key = jax.random.split(member, 3)
        params = init_params(k_net, env.obs_dim, env.n_modes, cfg.net_arch)
        state, obs = env.sample(k_env, n)
        carry = EnvCarry(state, obs, jnp.zeros(n, jnp.int32), jnp.zeros(n, jnp.float32))
        opt, sub = _start(subspace, member, params)
        return Runner(params, opt, carry, key, sub=sub)

    env_step = _make_env_step(cfg, env, shield)
    const = hyper_of(cfg)
    layout = _net_layout(env.obs_dim, env.n_modes, cfg.net_arch)  # of the flat theta

    @per_member
    def rollout_keys(key: Any) -> tuple[Any, Any, Any]:
        key, k_roll, k_perm = jax.random.split(key, 3)
        return key, jax.random.split(k_roll, t_len), k_perm

    def hyper(r: Runner) -> Hyper:
        if not traced:
            return const
        if r.hp is None:
            raise ValueError("make_parts(traced=True) needs Runner.hp set after init")
        return r.hp

    def rollout(r: Runner) -> tuple[Runner, tuple[Any, ...]]:
        """``n_steps`` batched environment steps, then GAE.

        Returns (Runner with the new env carry and key, (minibatch source arrays, per-step
        statistics)).
        """
        h = hyper(r)
        key, step_keys, k_perm = rollout_keys(r.key)
        env_c, (obs, action, logp, rew, done, trunc, final_obs, ep_ret, hit, bad) = jax.lax.scan(
            partial(env_step, r.params, h), r.env, step_keys
        )
        # values of the whole rollout in one pass (the parameters do not change inside it);
        # SB3 bootstraps truncated episodes: r += gamma V(final observation)
        v = value(r.params, obs.reshape(batch, -1)).reshape(t_len, n)
        v_final = value(r.params, final_obs.reshape(batch, -1)).reshape(t_len, n)
        rew = rew + h.gamma * jax.lax.stop_gradient(v_final) * trunc
        last_v = value(r.params, env_c.obs)

        adv = gae(v, rew, done, last_v, h.gamma, h.gae_lambda)
        ret = adv + v
        flat = tuple(x.reshape(batch, *x.shape[2:]) for x in (obs, action, logp, adv, ret))
        return r._replace(env=env_c, key=key), (flat, k_perm, (rew, done, ep_ret, hit, bad))

    def learn(r: Runner, data: tuple[Any, ...]) -> tuple[Runner, dict[str, Any]]:
        """The PPO2 update: n_epochs x n_minibatches clipped-surrogate Adam steps."""
        flat, k_perm, (rew, done, ep_ret, hit, bad) = data
        h = hyper(r)
        start, loss_fn = _trained_loss(h, r, subspace, layout)
        grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

        def epoch(c: tuple[Params, AdamState], k: Any) -> tuple[Any, Any]:
            perm = permutation(k, batch)  # = jax.random.permutation(k, batch), faster
            mbs = tuple(x[perm].reshape(cfg.n_minibatches, mb, *x.shape[1:]) for x in flat)

            def sgd(c2: tuple[Params, AdamState], b: tuple[Any, ...]) -> tuple[Any, Any]:
                (_, aux), grads = grad_fn(c2[0], b)
                params, opt, _ = adam_update(grads, c2[1], c2[0], h.learning_rate, h.max_grad_norm)
                return (params, opt), aux

            return jax.lax.scan(sgd, c, mbs)

        (params, opt), aux = jax.lax.scan(
            epoch, (start, r.opt), jax.random.split(k_perm, cfg.n_epochs)
        )
        params, sub = _materialise(params, r, subspace, layout)
        n_ep = jnp.sum(done)
        metrics = {
            "episodes": n_ep,
            "ep_return_mean": jnp.where(n_ep > 0, jnp.sum(ep_ret) / jnp.maximum(n_ep, 1), jnp.nan),
            "reward_mean": jnp.mean(rew),
            "interventions": jnp.sum(hit),
            "disallowed_modes_run": jnp.sum(bad),
            **{
                name: jnp.mean(a)
                for name, a in zip(
                    ("pg_loss", "value_loss", "entropy", "clip_fraction", "approx_kl"),
                    aux,
                    strict=True,
                )
            },
        }
        return r._replace(params=params, opt=opt, sub=sub), metrics

    def update(r: Runner) -> tuple[Runner, dict[str, Any]]:
        return learn(*rollout(r))

    def update_seeds(rs: Runner) -> tuple[Runner, dict[str, Any]]:
        # Environments are vmapped over seeds (one batched step for all), the gradient steps
        # run seed after seed (lax.map): XLA:CPU's batched matmuls of vmapped 64x64 MLPs
        # were measured 2x slower than the same matmuls one seed at a time.
        rs, data = jax.vmap(rollout)(rs)
        return jax.lax.map(lambda x: learn(*x), (rs, data))

    return Parts(init, update, update_seeds)


class Parts(NamedTuple):
    """The traceable pieces of the trainer (:func:`make_parts`)."""

    init: Callable[[Any], Runner]
    update: Callable[[Runner], tuple[Runner, dict[str, Any]]]
    update_seeds: Callable[[Runner], tuple[Runner, dict[str, Any]]]


def n_updates(cfg: TrainConfig) -> int:
    """Rollouts SB3 runs for ``cfg.timesteps`` (it stops at the first multiple of a rollout)."""
    return -(-cfg.timesteps // (cfg.n_envs * cfg.n_steps))


def make_train(
    cfg: TrainConfig, env: JaxEnv, shield: JaxShield | None = None
) -> Callable[[Any], tuple[Runner, dict[str, Any]]]:
    """PureJaxRL's shape: ``train(key) -> (final Runner, per-update metrics)`` for one seed.

    Traceable (``jax.jit(train)``); :func:`train` below runs many seeds with ``update_seeds``.
    """
    jax, _ = _jax()
    init, update, _ = make_parts(cfg, env, shield)
    total = n_updates(cfg)

    def train(key: Any) -> tuple[Runner, dict[str, Any]]:
        return jax.lax.scan(lambda r, _: update(r), init(key), None, length=total)

    return train


def default_shield(task: str, lam: float) -> Any:
    """The task's default lambda-shield (the one the SB3 trainer's BatchCore applies).

    Synthesised without importing :mod:`opsrl.envs.shielding` (which imports torch):
    :func:`opsrl.agents.trainers.default_shield`, the same synthesis.
    """
    from opsrl.agents.trainers import default_shield as synth

    return synth(task, float(lam))


def make_env(cfg: TrainConfig, seed: int = 0) -> tuple[JaxEnv, JaxShield | None]:
    """The jitted environment and shield of a config (``task_params`` applied)."""
    task = get_task(cfg.task)
    params = resolve_params(task, None, None, cfg.task_params)
    env = make_jax_env(cfg.task, params, cfg.obs_model, cfg.backend, seed=seed)
    shield = None
    if cfg.shield_file is not None:
        shield = _file_shield(cfg.shield_file, cfg.task, env)
    elif cfg.shield:
        shield = JaxShield.from_shield(default_shield(cfg.task, cfg.shield_lambda))
    return env, shield


def _file_shield(path: str, task: str, env: JaxEnv) -> JaxShield:
    """A shield file's runtime shield as lookup arrays, if the jitted env computes its labels.

    ConfigError (field ``shield_file``) for a file the task refuses
    (:func:`~opsrl.envs.shield_workflow.task_shield_from_file`) or whose abstraction reads a
    summary key the jitted environment does not give.
    """
    jax, _ = _jax()
    from opsrl.envs.shield_workflow import task_shield_from_file

    shield = task_shield_from_file(path, task)
    have = jax.eval_shape(lambda k: env.summary(env.sample(k, 1)[0]), jax.random.key(0))
    missing = [v.key for v in shield.abstraction.variables if v.key not in have]
    if missing:
        raise ConfigError(
            "shield_file", path, f"its abstraction reads {missing}, which trainer: jax's "
            f"{task} environment does not compute (it gives {sorted(have)}); use trainer: sb3",
        )  # fmt: skip
    return JaxShield.from_shield(shield)


# -- run directory ---------------------------------------------------------------------
def _metrics_csv(path: Path, metrics: dict[str, NDArray[Any]], rollout: int) -> None:
    import pandas as pd

    df = pd.DataFrame({k: np.asarray(v) for k, v in metrics.items()})
    df.insert(0, "num_timesteps", (np.arange(len(df)) + 1) * rollout)
    df.insert(0, "update", np.arange(len(df)) + 1)
    rundir.atomic_write(path, df.to_csv(index=False))


SHAPE_FIELDS = ("n_envs", "n_steps", "n_minibatches", "n_epochs", "net_arch", "timesteps")
"""TrainConfig fields that set array shapes or the number of updates: one value per program."""
_FREE_FIELDS = frozenset({"seed", "trainer", "torch_threads", "checkpoint_every"})


def expand_grid(
    cfg: TrainConfig,
    seeds: Sequence[int] | None = None,
    grid: Mapping[str, Sequence[float]] | None = None,
) -> list[TrainConfig]:
    """The members of ``cfg`` x ``grid`` x ``seeds``: settings outer, seeds inner.

    Settings are the cartesian product of the grid's values, in order. ``grid`` maps
    :data:`HYPER_FIELDS` names to values (ConfigError naming a field that is not one, e.g.
    ``n_steps``, which changes shapes, or a value its TrainConfig check refuses).
    """
    return rundir.expand_members(cfg, seeds, grid, HYPER_FIELDS, SHAPE_FIELDS, trainer="jax")


def check_members(configs: Sequence[TrainConfig]) -> None:
    """ConfigError unless ``configs`` can train as one program.

    They must agree on every field but the :data:`HYPER_FIELDS` (traced per member) and the
    seed; the error names the first field that differs (with :data:`SHAPE_FIELDS`: it changes
    array shapes). Two identical members (same settings and seed) are refused too.
    """
    if not configs:
        raise ConfigError("configs", [], "needs at least one TrainConfig")
    first = configs[0].to_dict()
    for c in configs[1:]:
        d = c.to_dict()
        for name, v in first.items():
            if name in HYPER_FIELDS or name in _FREE_FIELDS or d[name] == v:
                continue
            why = (
                "changes array shapes (or the number of updates)"
                if name in SHAPE_FIELDS
                else "changes the environment or shield"
            )
            raise ConfigError(
                name,
                [v, d[name]],
                f"differs between members of one program: it {why}; only "
                f"{', '.join(HYPER_FIELDS)} and the seed may differ (train the others as "
                "separate programs)",
            )
    keys = [(c.seed, hyper_of(c)) for c in configs]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ConfigError("configs", dup[0], "two members have the same seed and settings")


def member_dirs(configs: Sequence[TrainConfig]) -> list[str]:
    """Each member's directory inside the run directory (relative; ``""``: the run itself).

    One member: the run directory; several members with one setting: ``seed_<s>`` (as
    before grids); a grid: ``member_<k>`` in the order given.
    """
    return rundir.member_dirs(configs, HYPER_FIELDS)


def train(
    cfg: TrainConfig,
    out: Path,
    *,
    seeds: Sequence[int] | None = None,
    grid: Mapping[str, Sequence[float]] | None = None,
    force: bool = False,
    progress: bool = True,
    chunk: int = 32,
    resume: bool = False,
    subspace_dim: int | None = None,
    projection: str = "auto",
) -> dict[str, Any]:
    """Train one policy per seed and per setting of a grid as one program.

    ``seeds`` default to ``[cfg.seed]``; ``grid`` is ``{"ent_coef": [0.0, 0.1], ...}``
    (:data:`HYPER_FIELDS` only). Members are settings x seeds (:func:`expand_grid`); see
    :func:`train_members` (also for ``resume``, ``subspace_dim`` and ``projection``;
    :func:`stored_members` gives a run's own members).
    """
    return train_members(
        expand_grid(cfg, seeds, grid), out, force=force, progress=progress, chunk=chunk,
        resume=resume, subspace_dim=subspace_dim, projection=projection,
    )  # fmt: skip


def train_members(
    configs: Sequence[TrainConfig],
    out: Path,
    *,
    force: bool = False,
    progress: bool = True,
    chunk: int = 32,
    resume: bool = False,
    report: Callable[[str], None] | None = None,
    subspace_dim: int | None = None,
    projection: str = "auto",
) -> dict[str, Any]:
    """Train one policy per config as one jitted program (:func:`check_members`).

    Writes run directory ``out`` (layout: module docstring; the marker and lock of
    :mod:`opsrl.agents.rundir`; each member in :func:`member_dirs`) and returns the results.
    Where the members' :data:`HYPER_FIELDS` differ, those enter the program as traced
    per-member float32 values (:class:`Hyper`); otherwise as the constants of one config.
    Each member's environment and network draw from ``jax.random.key(seed)``: members with
    the same seed start from the same network and see the same first episodes.

    The program runs in chunks of ``chunk`` updates (one compiled function, the last chunk
    masked): progress shows after each, and the whole training state is checkpointed
    (:mod:`.jax_checkpoint`) every ``checkpoint_every`` timesteps (rounded up to whole chunks),
    at the end, and on Ctrl-C or SIGTERM, which then raise
    :class:`~opsrl.agents.interrupt.Interrupted` (nothing trained is lost). ``resume``:
    continue run ``out`` from its checkpoint (from update 0 without one); ``configs`` must be
    its members (:func:`stored_members`) up to ``timesteps`` and ``checkpoint_every``, and the
    result is bit for bit that of one uninterrupted run of the same length. ``report``
    receives messages meant for a user (where a resume starts).

    ``subspace_dim`` d (paper Sec. II.C, intrinsic dimension): random-subspace PPO, each
    member training d numbers theta_d with ``theta = theta0 + P theta_d`` (:class:`Subspace`;
    ``projection``: ``dense``, ``fastfood`` or ``auto``, :func:`choose_projection`). The saved
    ``policy.safetensors`` is the materialised theta in the usual layout; results.json adds
    ``subspace`` (d, D, the projection used), ``members.json`` records it for a resume
    (:func:`stored_subspace`).
    """
    jax, jnp = _jax()
    out = Path(out)
    configs = [c if c.trainer == "jax" else c.replace(trainer="jax") for c in configs]
    check_members(configs)
    if resume:
        _check_resume(out, configs)
    else:
        rundir.check_out(out, force=force)  # opsrl's own run directories only; nothing written
    cfg = configs[0]
    traced = len({hyper_of(c) for c in configs}) > 1
    env, shield = make_env(cfg, seed=cfg.seed)  # validates before any write
    sub = None
    if subspace_dim is not None:
        sub = Subspace.of(subspace_dim, projection, env.obs_dim, env.n_modes, cfg.net_arch)
    init, _, update_seeds = make_parts(cfg, env, shield, traced=traced, subspace=sub)
    total = n_updates(cfg)
    chunk = max(1, min(chunk, total))

    def run_chunk(r: Runner, n_active: Any) -> tuple[Runner, dict[str, Any]]:
        def body(rr: Runner, i: Any) -> tuple[Runner, dict[str, Any]]:
            return jax.lax.cond(i < n_active, update_seeds, _skip(update_seeds, rr), rr)

        rs, m = jax.lax.scan(body, r, jnp.arange(chunk))
        return rs, {k: v.T for k, v in m.items()}  # (members, updates)

    hp = None
    if traced:
        hp = Hyper(*(jnp.asarray([getattr(c, f) for c in configs], jnp.float32)
                     for f in HYPER_FIELDS))  # fmt: skip

    def v_init(keys: Any) -> Runner:
        return jax.lax.map(init, keys)._replace(hp=hp)  # member by member: see per_member

    program = _Program(jax.jit(v_init), jax.jit(run_chunk), total, chunk)
    say = report or (lambda _msg: None)
    extra = {"subspace_dim": subspace_dim, "projection": projection} if sub is not None else {}
    return _session(
        configs, out, program, force=force, resume=resume, progress=progress, say=say,
        extra=extra, record={"subspace": sub.info()} if sub is not None else {},
    )  # fmt: skip


def stored_members(run_dir: Path, timesteps: int | None = None) -> list[TrainConfig]:
    """The member configs of jax run ``run_dir`` (``members.json``), with a new ``timesteps``.

    What ``train_members(..., resume=True)`` continues: ``opsrl train --resume DIR``.
    """
    configs = jax_checkpoint.load_members(Path(run_dir))
    return [c.replace(timesteps=timesteps) for c in configs] if timesteps else configs


def stored_subspace(run_dir: Path) -> dict[str, Any]:
    """The ``subspace_dim`` / ``projection`` keywords run ``run_dir`` trained with ({}: none)."""
    return jax_checkpoint.load_extra(Path(run_dir))


def _check_resume(out: Path, configs: Sequence[TrainConfig]) -> None:
    """ConfigError unless ``configs`` are the stored members of run ``out`` (up to resumables)."""
    if not rundir.is_run_dir(out):
        raise ConfigError(
            "resume", str(out), f"not an opsrl run directory (no {rundir.STATUS} marker)"
        )
    stored = jax_checkpoint.load_members(out)
    where = str(out / jax_checkpoint.MEMBERS)
    if len(stored) != len(configs):
        raise ConfigError(
            "config", where, f"the run trains {len(stored)} members, {len(configs)} were given"
        )
    for k, (c, s) in enumerate(zip(configs, stored, strict=True)):
        diff = rundir.config_diff(c, s.to_dict(), "stored")
        if diff:
            raise ConfigError(
                "config",
                where,
                f"member {k} differs from the stored run: {', '.join(diff)}; a resume "
                "continues the stored members and may only change timesteps",
            )


class _Program(NamedTuple):
    """The compiled pieces of one jax training program (:func:`train_members`)."""

    v_init: Any  # member keys -> stacked Runner
    v_chunk: Any  # (Runner, n_active) -> (Runner, metrics (members, chunk))
    total: int  # updates to reach cfg.timesteps
    chunk: int


class _Start(NamedTuple):
    """Where a session starts: a Runner, the metrics so far, the updates done, time spent."""

    runner: Any
    metrics: dict[str, NDArray[Any]]
    n_updates: int
    state: dict[str, Any]


def _member_keys(configs: Sequence[TrainConfig]) -> Any:
    jax, jnp = _jax()
    # XLA's RngBitGenerator keys ("rbg"): ~20 % faster training than threefry on CPU
    return jnp.stack([jax.random.key(c.seed, impl="rbg") for c in configs])


def _session(
    configs: list[TrainConfig],
    out: Path,
    program: _Program,
    *,
    force: bool,
    resume: bool,
    progress: bool,
    say: Callable[[str], None],
    extra: dict[str, Any] | None = None,
    record: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Claim (or reopen) run ``out``, load a resume's checkpoint, train; Ctrl-C: Interrupted.

    ``extra``: program keywords beside the configs (the subspace) recorded in members.json;
    ``record``: entries every results.json (the run's and each member's) adds.
    """
    jax, _ = _jax()
    cfg = configs[0]
    ckpt_path = out / rundir.CHECKPOINT
    with rundir.Session(out, trainer="jax") as session:  # lock, signals, Ctrl-C -> Interrupted
        signals = session.signals
        with signals.deferred():
            start = None
            if resume:
                session.reopen()
                if ckpt_path.exists():  # checked against this program before any write
                    template = jax.eval_shape(program.v_init, _member_keys(configs))
                    runner, metrics, state = jax_checkpoint.load(ckpt_path, template)
                    start = _Start(runner, metrics, state["n_updates"], state)
                else:  # stopped before its first chunk: train from update 0
                    _clear_members(out, configs)
            else:
                session.claim(force)  # marker, lock; deletes opsrl's files
            cfg.save(out / rundir.CONFIG)  # records a resume's new timesteps
            jax_checkpoint.save_members(out, configs, member_dirs(configs), extra)
            rollout = cfg.n_envs * cfg.n_steps
            done = start.n_updates * rollout if start else 0
            session.status("running", done, checkpoint=bool(start))
        if resume:
            at = f"at step {done:,}" if start else f"from step 0 (no {rundir.CHECKPOINT} yet)"
            say(f"resuming {out} {at}; training to {program.total * rollout:,} timesteps")
        return _run(configs, out, program, progress, signals, start, record or {})


def _interrupted(e: KeyboardInterrupt) -> Interrupted:
    """``e`` as an :class:`Interrupted` (a plain Ctrl-C outside the main thread: SIGINT)."""
    return e if isinstance(e, Interrupted) else Interrupted(getattr(e, "signum", signal.SIGINT))


def _clear_members(out: Path, configs: Sequence[TrainConfig]) -> None:
    """Forget the outputs of a run that never checkpointed (it starts again from update 0)."""
    rundir.clear_progress(out)
    for rel in member_dirs(configs):
        if rel:
            shutil.rmtree(out / rel, ignore_errors=True)
    for name in (POLICY_FILE, "metrics.csv"):
        (out / name).unlink(missing_ok=True)


def _run(
    configs: list[TrainConfig],
    out: Path,
    program: _Program,
    progress: bool,
    signals: Signals,
    start: _Start | None,
    record: dict[str, Any],
) -> dict[str, Any]:
    """Compile, run the chunks (checkpointing), and write every member's outputs.

    Each chunk's results are committed (Runner, metrics, update count together, signals held
    back) only once computed, so a checkpoint always holds one consistent state.
    """
    jax, _ = _jax()
    cfg = configs[0]
    rollout = cfg.n_envs * cfg.n_steps
    total, chunk = program.total, program.chunk
    t0 = time.perf_counter()
    runner = start.runner if start else program.v_init(_member_keys(configs))
    jax.block_until_ready(runner)
    done0 = start.n_updates if start else 0
    if done0 < total:
        jax.block_until_ready(program.v_chunk(runner, 0))  # compile (masked chunk: no update)
    compile_s = time.perf_counter() - t0
    parts: list[dict[str, NDArray[Any]]] = [start.metrics] if start and start.n_updates else []
    done, saved = done0, (done0 if start else None)
    prior = start.state if start else {}
    every = cfg.checkpoint_every
    next_at = (done * rollout // every + 1) * every if every else 0
    status, stop = "done", None
    t1, c1 = time.perf_counter(), time.process_time()

    def save(status: str, outputs: bool = True) -> dict[str, Any]:
        """Checkpoint (unless done already), then every member's outputs or just the marker.

        Signals are held back meanwhile. The periodic checkpoints write no outputs: those
        (pandas CSVs) cost ~20 ms per member, the checkpoint ~8 ms for five members.
        """
        nonlocal saved
        with signals.deferred():
            clock = {
                "train_wall_s": prior.get("train_wall_s", 0.0) + time.perf_counter() - t1,
                "train_cpu_s": prior.get("train_cpu_s", 0.0) + time.process_time() - c1,
            }
            if done and saved != done:
                _checkpoint(out, runner, parts, done, rollout, clock)
                saved = done
            if not outputs:
                rundir.write_status(out, status, done * rollout, trainer="jax", checkpoint=True)
                return {}
            timing = {"compile_s": compile_s, "t1": t1, "c1": c1, "done0": done0, **clock}
            return _write_outputs(
                configs, out, runner, _concat(parts), done, status, timing, record
            )

    bar = _Bar(progress, total, done, rollout)
    try:
        with bar:
            while done < total:
                k = min(chunk, total - done)
                new, m = program.v_chunk(runner, k)
                part = {name: np.asarray(a)[:, :k] for name, a in m.items()}
                jax.block_until_ready(new)
                with signals.deferred():  # one consistent state, whatever signal comes
                    runner, done = new, done + k
                    parts.append(part)
                bar.advance(done, part)
                if every and done * rollout >= next_at:
                    save("running", outputs=False)  # what a killed run resumes from
                    next_at = (done * rollout // every + 1) * every
    except KeyboardInterrupt as e:
        status = "interrupted"
        stop = _interrupted(e)
    results = save(status)
    if stop is not None:
        stop.checkpoint_timesteps = saved * rollout if saved else None
        raise stop
    return results


def _concat(parts: list[dict[str, NDArray[Any]]]) -> dict[str, NDArray[Any]]:
    """The per-member metrics of the chunks so far, (members, updates) each."""
    if not parts:
        return {}
    return {name: np.concatenate([p[name] for p in parts], axis=1) for name in parts[0]}


def _checkpoint(
    out: Path,
    runner: Runner,
    parts: list[dict[str, NDArray[Any]]],
    done: int,
    rollout: int,
    clock: dict[str, float],
) -> None:
    """The whole training state after ``done`` updates (:mod:`.jax_checkpoint`)."""
    state = {"n_updates": done, "num_timesteps": done * rollout, **clock}
    jax_checkpoint.save(out / rundir.CHECKPOINT, runner, _concat(parts), state)
    parts[:] = [_concat(parts)]  # one array per metric from now on: no quadratic copying


class _Bar:
    """The progress bar of the chunk loop (rich, on stderr, with an ETA); off: silent."""

    def __init__(self, on: bool, total: int, done: int, rollout: int) -> None:
        self.rollout = rollout
        self._bar: Any = None
        self._task: Any = None
        if on:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("updates"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
            )
            self._task = self._bar.add_task("training", total=total, completed=done)

    def __enter__(self) -> _Bar:
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()

    def advance(self, done: int, part: dict[str, NDArray[Any]]) -> None:
        """Show ``done`` updates and the members' mean episode return of the last one."""
        if self._bar is None:
            return
        last = part["ep_return_mean"][:, -1]
        ret = float(np.nanmean(last)) if np.isfinite(last).any() else float("nan")
        desc = f"{done * self.rollout:,} steps  ep_return {ret:.4f}"
        self._bar.update(self._task, completed=done, description=desc)


def _write_outputs(
    configs: list[TrainConfig],
    out: Path,
    runner: Runner,
    metrics: dict[str, NDArray[Any]],
    done: int,
    status: str,
    timing: dict[str, Any],
    record: dict[str, Any],
) -> dict[str, Any]:
    """Every member's policy, metrics and results, the run's results and its marker.

    ``record`` (e.g. the subspace) is added to the run's and every member's results.json.
    """
    cfg = configs[0]
    wall, cpu = time.perf_counter() - timing["t1"], time.process_time() - timing["c1"]
    rollout = cfg.n_envs * cfg.n_steps
    steps = done * rollout
    varying = rundir.varying(configs, HYPER_FIELDS)
    trained = (done - timing["done0"]) * rollout
    session: dict[str, Any] = {
        "num_timesteps": steps, "trained_timesteps": trained, "wall_s": wall,
        "env_steps_per_s": trained * len(configs) / wall if wall > 0 else None,
        "reward_statistic": rundir.JAX_REWARD_STATISTIC,
        "timing": {"compile_s": timing["compile_s"], "cpu_s": cpu,  # cpu: all threads
                   "train_wall_s": timing["train_wall_s"]},  # all sessions together
        **record,
    }  # fmt: skip
    members = []
    for i, (c, rel) in enumerate(zip(configs, member_dirs(configs), strict=True)):
        d = out / rel if rel else out
        d.mkdir(exist_ok=True)
        if d != out:
            c.save(d / "config.yaml")
        params = {k: np.asarray(v[i]) for k, v in runner.params.items()}
        save_policy(params, d / POLICY_FILE, {"task": cfg.task, "obs_model": cfg.obs_model})
        seed_m = {k: v[i] for k, v in metrics.items()}
        if metrics:
            _metrics_csv(d / "metrics.csv", seed_m, rollout)
            rundir.write_tensorboard(d / rundir.TENSORBOARD, seed_m, rollout)
        last = seed_m.get("ep_return_mean", np.zeros(0))[-10:]
        tail = last[np.isfinite(last)]
        n_ep = seed_m.get("episodes", np.zeros(0))[-10:][np.isfinite(last)]
        member: dict[str, Any] = {
            "seed": c.seed, "settings": {f: getattr(c, f) for f in varying},
            "final_train_reward": float(tail.mean()) if tail.size else None,
            "failure_rate": None, "episodes": int(n_ep.sum()) if tail.size else 0,
        }  # fmt: skip
        if d != out:
            own = rundir.member_result(**member, policy=POLICY_FILE)
            rundir.write_results(d, rundir.results_document("jax", status, [own], **session))
        rel_policy = f"{rel}/{POLICY_FILE}" if rel else POLICY_FILE
        members.append(rundir.member_result(**member, policy=rel_policy, dir=rel))
    grid = {f: list(dict.fromkeys(getattr(c, f) for c in configs)) for f in varying}
    extra: dict[str, Any] = {"grid": grid} if varying else {}
    results = rundir.results_document("jax", status, members, **session, **extra)
    rundir.write_results(out, results)
    rundir.write_status(out, status, steps, trainer="jax", checkpoint=done > 0)
    return results


def _skip(update: Callable[[Runner], tuple[Runner, Any]], r: Runner) -> Callable[[Runner], Any]:
    """The no-op branch of a masked update: same output structure, zero metrics."""
    jax, jnp = _jax()
    shapes = jax.eval_shape(update, r)[1]

    def skip(rr: Runner) -> tuple[Runner, dict[str, Any]]:
        return rr, {
            k: jnp.full(s.shape, jnp.nan if jnp.issubdtype(s.dtype, jnp.floating) else 0, s.dtype)
            for k, s in shapes.items()
        }

    return skip


# -- the Trainer (opsrl.agents.trainers) ---------------------------------------------------
class JaxTrainer:
    """The jitted PPO behind :class:`opsrl.agents.trainers.Trainer` (all members one program).

    Options of :meth:`train`: ``chunk``, ``subspace_dim``, ``projection`` (:func:`train`).
    """

    name = "jax"

    def check(self, cfg: TrainConfig) -> None:
        """ConfigError for what this trainer cannot do: action masking (the preemptive shield)."""
        if cfg.trainer != self.name:
            raise ConfigError("trainer", cfg.trainer, f"this is trainer {self.name!r}")
        if cfg.action_masking:
            raise ConfigError("action_masking", True, "is not supported by trainer: jax (the "
                              "post-posed shield is; or use trainer: sb3)")  # fmt: skip

    def train(
        self,
        cfg: TrainConfig,
        out: Path,
        *,
        seeds: Sequence[int] | None = None,
        grid: Mapping[str, Sequence[float]] | None = None,
        force: bool = False,
        progress: bool = True,
        report: Callable[[str], None] | None = None,
        **options: Any,
    ) -> dict[str, Any]:
        """:func:`train` (``options``: ``chunk``, ``subspace_dim``, ``projection``)."""
        if options.get("export_sb3"):
            raise ConfigError("export_sb3", True, "writes a stable-baselines3 zip: it needs "
                              "trainer: sb3")  # fmt: skip
        options.pop("export_sb3", None)
        bad = sorted(set(options) - {"chunk", "subspace_dim", "projection"})
        if bad:
            raise ConfigError(bad[0], options[bad[0]], "is not an option of trainer: jax")
        self.check(cfg)
        return train(cfg, out, seeds=seeds, grid=grid, force=force, progress=progress, **options)

    def resume(
        self,
        run_dir: Path,
        timesteps: int | None = None,
        *,
        progress: bool = True,
        report: Callable[[str], None] | None = None,
        cfg: TrainConfig | None = None,
    ) -> dict[str, Any]:
        """Continue the stored members of ``run_dir`` (:func:`stored_members`)."""
        members = stored_members(run_dir, timesteps)
        return train_members(
            members, Path(run_dir), progress=progress, resume=True, report=report,
            **stored_subspace(run_dir),
        )  # fmt: skip

    def load(self, run_dir: Path) -> Any:
        """A run (or one member) as a :class:`JaxMLPPolicy`, with the shield it trained behind."""
        from opsrl.agents.trainers import LoadedRun, run_shield

        cfg, policy = load_run(Path(run_dir))
        return LoadedRun(cfg, policy, run_shield(cfg), Path(run_dir))

    def network(self, run: Any) -> tuple[list[Any], str]:
        """The loaded policy's network (:func:`~opsrl.agents.jax_policy.policy_layers`)."""
        return policy_layers(run.policy.params)
