"""Jax-trained PPO policies: the networks, their safetensors file, and the Policy view.

The networks are stable-baselines3's default ``MlpPolicy`` for discrete modes: separate policy
and value MLPs (``net_arch`` hidden layers each, tanh), float32, orthogonally initialised
(gain sqrt(2) hidden, 0.01 policy head, 1 value head, zero biases). Their parameters are a
flat mapping ``"pi/0/w", "pi/0/b", ..., "pi/out/w", "vf/out/b" -> array`` saved as
``policy.safetensors`` (plain float32 arrays, never pickled) in a jax run directory
(:mod:`.jax_ppo`), and :class:`JaxMLPPolicy` evaluates it through the Policy protocol
(``act(obs, step) -> modes``: the arg-max mode, deterministic) for :mod:`.evaluate`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from opsrl.config import TrainConfig, from_dict, load_yaml
from opsrl.tasks.base import ConfigError
from opsrl.xp import jax_numpy

Params = dict[str, Any]  # "pi/0/w", "pi/0/b", ..., "pi/out/w", "vf/out/b" -> arrays
POLICY_FILE = "policy.safetensors"


def _jax() -> tuple[Any, Any]:
    jnp = jax_numpy()
    if jnp is None:  # pragma: no cover
        raise ConfigError("trainer", "jax", "needs jax installed")
    import jax

    return jax, jnp


# -- networks ---------------------------------------------------------------------------------
def init_params(key: Any, obs_dim: int, n_modes: int, net_arch: Sequence[int]) -> Params:
    """Orthogonal init as SB3's ActorCriticPolicy: sqrt(2) hidden, 0.01 pi head, 1 vf head."""
    jax, jnp = _jax()
    params: Params = {}
    for net, out, head_gain in (("pi", n_modes, 0.01), ("vf", 1, 1.0)):
        sizes = [obs_dim, *net_arch]
        for k, (i, o) in enumerate(itertools.pairwise(sizes)):
            key, sub = jax.random.split(key)
            init = jax.nn.initializers.orthogonal(math.sqrt(2.0))
            params[f"{net}/{k}/w"] = init(sub, (i, o), jnp.float32)
            params[f"{net}/{k}/b"] = jnp.zeros(o, jnp.float32)
        key, sub = jax.random.split(key)
        params[f"{net}/out/w"] = jax.nn.initializers.orthogonal(head_gain)(
            sub, (sizes[-1], out), jnp.float32
        )
        params[f"{net}/out/b"] = jnp.zeros(out, jnp.float32)
    return params


def _mlp(params: Params, net: str, x: Any, xp: Any) -> Any:
    k = 0
    while f"{net}/{k}/w" in params:
        x = xp.tanh(x @ params[f"{net}/{k}/w"] + params[f"{net}/{k}/b"])
        k += 1
    return x @ params[f"{net}/out/w"] + params[f"{net}/out/b"]


def policy_logits(params: Params, obs: Any, xp: Any = None) -> Any:
    """Mode logits (N, A) of observations (N, dim) (float32)."""
    return _mlp(params, "pi", obs, xp if xp is not None else _jax()[1])


def value(params: Params, obs: Any) -> Any:
    """State values (N,)."""
    return _mlp(params, "vf", obs, _jax()[1])[..., 0]


def save_policy(params: Params, path: Path, meta: dict[str, str] | None = None) -> None:
    """Network weights as plain float32 arrays (safetensors; never pickled)."""
    from safetensors.numpy import save_file

    tmp = path.with_suffix(".tmp")
    save_file({k: np.asarray(v, np.float32) for k, v in params.items()}, str(tmp), meta)
    tmp.replace(path)


def load_policy_params(path: Path) -> dict[str, NDArray[np.float32]]:
    """The arrays of a ``policy.safetensors`` (ConfigError naming the file if malformed)."""
    from safetensors.numpy import load_file

    try:
        params = load_file(str(path))
    except Exception as e:  # safetensors raises its own error types for bad headers
        raise ConfigError("run", str(path), f"not a readable safetensors file: {e}") from e
    for net in ("pi", "vf"):
        for part in ("w", "b"):
            if f"{net}/out/{part}" not in params:
                raise ConfigError("run", str(path), f"holds no array {net}/out/{part}")
    return params


class JaxMLPPolicy:
    """A jax-trained policy as a Policy: arg-max of the policy network (deterministic).

    Evaluates with the same jitted forward pass the trainer samples from, so the actions on
    an observation batch equal the trainer's greedy actions exactly.
    """

    def __init__(self, params: dict[str, Any], name: str = "ppo (jax)") -> None:
        jax, jnp = _jax()
        self.name = name
        self.params = {k: jnp.asarray(v, jnp.float32) for k, v in params.items()}
        self._act = jax.jit(lambda p, o: jnp.argmax(policy_logits(p, o), axis=-1))

    @classmethod
    def load(cls, path: Path, name: str = "ppo (jax)") -> JaxMLPPolicy:
        """The policy saved in ``path`` (a ``policy.safetensors``; never unpickled)."""
        return cls(load_policy_params(Path(path)), name)

    def act(self, obs: NDArray[np.float32], step: NDArray[np.int64]) -> NDArray[np.int64]:
        """The deterministic mode (argmax of the logits) of each observation (N, dim)."""
        _, jnp = _jax()
        a = self._act(self.params, jnp.asarray(np.asarray(obs, np.float32)))
        return np.asarray(a, dtype=np.int64).reshape(-1)


def policy_layers(params: dict[str, Any]) -> tuple[list[Any], str]:
    """The policy network as ``([(W (out, in), b)], "tanh")``.

    Its ``"pi/k/w"`` arrays are (in, out) (``x @ w``), so each is transposed.
    """
    layers = []
    k = 0
    while f"pi/{k}/w" in params:
        layers.append((np.asarray(params[f"pi/{k}/w"]).T.copy(), np.asarray(params[f"pi/{k}/b"])))
        k += 1
    layers.append((np.asarray(params["pi/out/w"]).T.copy(), np.asarray(params["pi/out/b"])))
    return [(w.astype(np.float32), b.astype(np.float32)) for w, b in layers], "tanh"


def load_run(run_dir: Path) -> tuple[TrainConfig, JaxMLPPolicy]:
    """Config and policy of a jax run directory (or one seed's ``seed_<s>/`` of it)."""
    run_dir = Path(run_dir)
    cfg = from_dict(load_yaml(run_dir / "config.yaml"), source=str(run_dir / "config.yaml"))
    from opsrl.agents.rundir import only_member

    path = only_member(run_dir, POLICY_FILE) / POLICY_FILE
    return cfg, JaxMLPPolicy.load(path, name=f"{'shielded ' if cfg.shield else ''}ppo-jax")
