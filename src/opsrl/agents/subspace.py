"""Random-subspace training (paper Sec. II.C, the intrinsic dimension of Sec. V.D; Li et al. 2018).

One implementation for both trainers: the network's D parameters are ``theta = theta0 + P
theta_d`` and only the d numbers theta_d train. :func:`project` applies P (dense: one matrix
product, the same operation in jax and torch; fastfood: the O(D) transform, jax); P is drawn
by :func:`make_projection` (jax: ``jax.random`` from the member key, dense QR or fastfood) or
:func:`dense_projection_torch` (stable-baselines3's torch ``SubspacePolicy`` of
:mod:`opsrl.studies.intrinsic_dim`: QR of a seeded torch Gaussian, float64 then float32), each
trainer keeping the draws it always made. :class:`Subspace` is the jax trainer's per-program
record (d, projection, D); :func:`choose_projection` the rule both use.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

from opsrl.agents.jax_policy import Params, _jax, init_params
from opsrl.errors import ConfigError

# -- random-subspace training (paper Sec. II.C; Li et al. 2018) ----------------------------------
PROJECTIONS = ("auto", "dense", "fastfood")
DENSE_MAX = 2**20
"""``projection="auto"``: dense while D * d <= this many floats (4 MiB a member), else fastfood:
measured in a scan on stationkeeping (D = 9,220), a gradient step through dense P costs 0.11 ms at
d = 30, 0.68 ms at d = 300 and 4.5 ms at d = 1,000, through fastfood 0.5-0.57 ms at any d."""
_SUBSPACE_SALT = 0x5B5
"""``fold_in`` constant of the projection's key (the member's key itself is left unsplit)."""


class SubState(NamedTuple):
    """A member's subspace: ``theta = theta0 + P theta_d`` (:func:`expand`).

    ``proj`` is ``(P,)`` (dense, D x d) or ``(B, perm, G)`` (fastfood, length L each).
    """

    theta_d: Any
    theta0: Any
    proj: tuple[Any, ...]


def fwht(x: Any) -> Any:
    """Unnormalised Walsh-Hadamard transform of the last axis (length L = 2^k): ``H_L x``.

    ``H_L`` is Sylvester's ``[[H, H], [H, -H]]`` (``scipy.linalg.hadamard``); log2 L butterfly
    stages, each a reshape to (..., L / 2h, 2, h) and ``(a + b, a - b)``: O(L log L).
    """
    _, jnp = _jax()
    n = x.shape[-1]
    if n & (n - 1):
        raise ValueError(f"fwht needs a power-of-two length, got {n}")
    lead, h = x.shape[:-1], 1
    while h < n:
        y = x.reshape(*lead, n // (2 * h), 2, h)
        a, b = y[..., 0, :], y[..., 1, :]
        x = jnp.stack([a + b, a - b], axis=-2).reshape(*lead, n)
        h *= 2
    return x


def fastfood_len(n_params: int) -> int:
    """L = 2^ceil(log2 D): the padded length of the fastfood transform."""
    return 1 << max(0, (int(n_params) - 1).bit_length())


def choose_projection(n_params: int, d: int, projection: str = "auto") -> str:
    """The projection used: ``auto`` is ``dense`` when D * d <= :data:`DENSE_MAX`, else fastfood.

    ConfigError for an unknown name or a d outside [1, D] (dense) / [1, L] (fastfood).
    """
    if projection not in PROJECTIONS:
        raise ConfigError("projection", projection, f"choose one of {list(PROJECTIONS)}")
    if projection == "auto":
        projection = "dense" if n_params * d <= DENSE_MAX else "fastfood"
    top = n_params if projection == "dense" else fastfood_len(n_params)
    if isinstance(d, bool) or not isinstance(d, int) or not 1 <= d <= top:
        raise ConfigError("subspace_dim", d, f"must be an integer in [1, {top}] ({projection})")
    return projection


def make_projection(key: Any, n_params: int, d: int, kind: str) -> tuple[Any, ...]:
    """The random arrays of a D x d projection (``kind`` ``dense`` or ``fastfood``).

    dense: ``(P,)`` with P the Q of the reduced QR of a D x d standard-normal matrix
    (orthonormal columns; D * d floats). fastfood: ``(B, perm, G)``, B random +-1, perm a
    random permutation of range(L), G standard normal (3 L numbers); see :func:`project`.
    """
    jax, jnp = _jax()
    if kind == "dense":
        q, _ = jnp.linalg.qr(jax.random.normal(key, (n_params, d), jnp.float32))
        return (q,)
    n = fastfood_len(n_params)
    kb, kp, kg = jax.random.split(key, 3)
    b = jax.random.rademacher(kb, (n,), jnp.float32)
    g = jax.random.normal(kg, (n,), jnp.float32)
    return b, jax.random.permutation(kp, n).astype(jnp.int32), g


def project(proj: tuple[Any, ...], theta_d: Any, n_params: int) -> Any:
    """``P theta_d`` (length D) for the arrays of :func:`make_projection` (or a torch ``(P,)``).

    Fastfood (Li et al. 2018, after Le, Sarlos & Smola 2013): pad theta_d to L, then
    ``V x = H G Pi H B x`` (H unnormalised Walsh-Hadamard, :func:`fwht`), keep the first D
    entries. Column j of V is ``H G Pi (b_j H e_j)``: ``Pi H B e_j`` has entries +-1, so
    ``||V e_j||^2 = (G u)^T H^T H (G u) = L sum(G^2)`` exactly (H^T H = L I). Dividing by
    ``sqrt(L sum(G^2))`` makes every column in R^L unit norm; keeping D of its L entries
    leaves an expected squared norm D / L, so a further ``1 / sqrt(D / L)`` gives column norms
    ~1 (together: ``1 / sqrt(D sum(G^2))``). Columns are only nearly orthogonal (unlike dense).
    """
    if len(proj) == 1:  # dense: one matrix product, whatever the array type (jax or torch)
        return proj[0] @ theta_d
    _, jnp = _jax()
    b, perm, g = proj
    x = jnp.pad(theta_d, (0, b.shape[0] - theta_d.shape[0]))
    x = fwht(g * fwht(b * x)[perm])[:n_params]
    return x / jnp.sqrt(n_params * jnp.sum(g * g))


def _flat_layout(params: Params) -> list[tuple[str, tuple[int, ...]]]:
    """(name, shape) in the fixed flattening order: sorted names (pi before vf)."""
    return [(k, tuple(params[k].shape)) for k in sorted(params)]


def _net_layout(obs_dim: int, n_modes: int, net_arch: Sequence[int]) -> list[Any]:
    """The :func:`_flat_layout` of the networks of :func:`init_params` (shapes only)."""
    jax, _ = _jax()
    shapes = jax.eval_shape(lambda: init_params(jax.random.key(0), obs_dim, n_modes, net_arch))
    return _flat_layout(shapes)


def flatten_params(params: Params) -> Any:
    """The network's D parameters as one vector (:func:`_flat_layout` order)."""
    _, jnp = _jax()
    return jnp.concatenate([params[k].reshape(-1) for k, _ in _flat_layout(params)])


def unflatten_params(flat: Any, layout: Sequence[tuple[str, tuple[int, ...]]]) -> Params:
    """Inverse of :func:`flatten_params` for the layout of a template network."""
    out, i = {}, 0
    for k, shape in layout:
        n = math.prod(shape)
        out[k] = flat[i : i + n].reshape(shape)
        i += n
    return out


def count_params(obs_dim: int, n_modes: int, net_arch: Sequence[int]) -> int:
    """D: the number of parameters of the policy and value networks together."""
    return sum(math.prod(shape) for _, shape in _net_layout(obs_dim, n_modes, net_arch))


class Subspace(NamedTuple):
    """Random-subspace PPO of a program: ``d`` trained numbers, ``projection`` dense/fastfood.

    Every member trains ``theta_d`` (d numbers, zero at the start) with
    ``theta = theta0 + P theta_d``: theta0 is the member's usual initialisation (the one the
    full network of that seed starts from) and P is drawn from ``fold_in(member key,
    0x5B5)`` (the member key is ``jax.random.key(seed, impl="rbg")``; folding leaves the
    key's own draws, the network and the episodes, unchanged). Use :meth:`of`.
    """

    d: int
    projection: str
    n_params: int

    @classmethod
    def of(cls, d: int, projection: str, obs_dim: int, n_modes: int, arch: Sequence[int]) -> Any:
        """The program's subspace (the projection chosen by :func:`choose_projection`)."""
        n = count_params(obs_dim, n_modes, arch)
        return cls(int(d), choose_projection(n, d, projection), n)

    def info(self) -> dict[str, Any]:
        """What results.json records: d, D, the projection and how P is seeded."""
        return {"d": self.d, "D": self.n_params, "projection": self.projection,
                "auto_rule": f"dense if D * d <= {DENSE_MAX} else fastfood",
                "projection_key": "fold_in(jax.random.key(seed, impl='rbg'), 0x5B5)"}  # fmt: skip

    def start(self, key: Any, params: Params) -> SubState:
        """The member's SubState: theta_d = 0, theta0 = ``params`` flattened, P from ``key``."""
        _, jnp = _jax()
        proj = make_projection(jax_fold(key), self.n_params, self.d, self.projection)
        return SubState(jnp.zeros(self.d, jnp.float32), flatten_params(params), proj)

    def expand(self, s: SubState, theta_d: Any, layout: Any) -> Params:
        """The network parameters ``theta0 + P theta_d`` (differentiable in theta_d)."""
        return unflatten_params(s.theta0 + project(s.proj, theta_d, self.n_params), layout)


def jax_fold(key: Any) -> Any:
    """The projection's key of a member key (:class:`Subspace`)."""
    jax, _ = _jax()
    return jax.random.fold_in(key, _SUBSPACE_SALT)


def dense_projection_torch(n_params: int, d: int, seed: int) -> Any:
    """A D x d torch matrix with orthonormal columns: QR of a seeded standard-normal matrix.

    The sb3 trainer's draw (``torch.Generator().manual_seed(seed)``, float64 QR, then float32);
    :func:`project` applies it as it applies the jax trainer's dense P.
    """
    import torch

    if not 1 <= d <= n_params:
        raise ConfigError("d", d, f"must be in [1, D = {n_params}]")
    g = torch.Generator().manual_seed(int(seed))
    q, _ = torch.linalg.qr(torch.randn(n_params, d, generator=g, dtype=torch.float64))
    return q.to(torch.float32)
