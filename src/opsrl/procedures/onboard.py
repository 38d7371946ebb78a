"""Onboard policy (paper Fig. 4): observation -> shielded mode, in numpy alone.

``opsrl export`` writes a policy as plain arrays (``np.savez``; read with
``allow_pickle=False``). Format ``opsrl-onboard/1``: ``n_layers`` dense layers ``W{i}`` (out,
in), ``b{i}`` (out,), ``activation`` (``tanh`` | ``relu``) after every layer but the last,
whose argmax is the mode. With ``shielded`` true, per shield variable ``v{j}_M`` (k, dim),
``v{j}_reduce``, ``v{j}_scale`` and ``v{j}_thresholds`` recover the variable from the
observation and label it (a value on a threshold takes the lower label); ``shield_lookup``
maps the labels to a safety state, ``shield_allowed`` (S, A) and ``shield_strategy`` (S,)
replace a disallowed mode (paper Fig. 2). This module imports only numpy (and typing).
"""

from typing import Any

import numpy as np

ACTIVATIONS: dict[str, Any] = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0)}


def load(path: str) -> dict[str, Any]:
    """The arrays of an exported policy (a dict); never unpickles."""
    with np.load(path, allow_pickle=False) as z:
        p = {k: z[k] for k in z.files}
    if str(p["format"]) != "opsrl-onboard/1":
        raise ValueError(f"{path}: not an opsrl-onboard/1 policy")
    p["layers"] = [(p[f"W{i}"], p[f"b{i}"]) for i in range(int(p["n_layers"]))]
    p["act"] = ACTIVATIONS[str(p["activation"])]
    return p


def network_mode(p: dict[str, Any], obs: np.ndarray) -> int:
    """The network's mode for one observation (dim,): argmax of the logits."""
    x = np.asarray(obs, dtype=np.float32)
    for W, b in p["layers"][:-1]:
        x = p["act"](W @ x + b)
    W, b = p["layers"][-1]
    return int(np.argmax(W @ x + b))


def shield_state(p: dict[str, Any], obs: np.ndarray) -> int:
    """The safety state of one observation (index into ``shield_allowed``)."""
    x = np.asarray(obs, dtype=np.float64)
    levels = []
    for j in range(int(p["n_vars"])):
        v = p[f"v{j}_M"] @ x
        red = str(p[f"v{j}_reduce"])
        v = np.sqrt(v @ v) if red == "norm" else (np.max(np.abs(v)) if red == "max_abs" else v[0])
        levels.append(int(np.searchsorted(p[f"v{j}_thresholds"], v * p[f"v{j}_scale"], "left")))
    return int(p["shield_lookup"][tuple(levels)])


def act(p: dict[str, Any], obs: np.ndarray) -> int:
    """The mode to run for one observation: the network's, replaced if the shield forbids it."""
    a = network_mode(p, obs)
    if not bool(p["shielded"]):
        return a
    q = shield_state(p, obs)
    if p["shield_allowed"][q, a] or p["shield_strategy"][q] < 0:
        return a
    return int(p["shield_strategy"][q])
