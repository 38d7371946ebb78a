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
    """The arrays of an exported policy (a dict, plus ready-to-use ``layers``, ``vars``)."""
    with np.load(path, allow_pickle=False) as z:  # plain arrays only: never unpickles
        p = {k: z[k] for k in z.files}
    if str(p["format"]) != "opsrl-onboard/1":
        raise ValueError(f"{path}: not an opsrl-onboard/1 policy")
    p["layers"] = [(p[f"W{i}"], p[f"b{i}"]) for i in range(int(p["n_layers"]))]
    p["act"] = ACTIVATIONS[str(p["activation"])]
    p["vars"] = []
    for j in range(int(p["n_vars"])):
        M, red = p[f"v{j}_M"], str(p[f"v{j}_reduce"])
        unit = red == "none" and M.shape[0] == 1 and np.count_nonzero(M) == 1 and M.max() == 1
        col = int(np.argmax(M[0])) if unit else None  # the observation's own column
        th = [float(t) for t in p[f"v{j}_thresholds"]]
        p["vars"].append((col, M, red, float(p[f"v{j}_scale"]), th))
    if bool(p["shielded"]):
        p["allowed"] = p["shield_allowed"].tolist()
        p["strategy"] = p["shield_strategy"].tolist()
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
    for col, M, reduce, scale, thresholds in p["vars"]:
        if col is not None:  # the observation holds the variable itself, scaled
            v = float(x[col]) * scale
        else:
            y = M @ x
            r = {"norm": np.sqrt(y @ y), "max_abs": np.abs(y).max()}.get(reduce, y[0])
            v = float(r) * scale
        levels.append(sum(t < v for t in thresholds))  # on a threshold: the lower label
    return int(p["shield_lookup"][tuple(levels)])


def act(p: dict[str, Any], obs: np.ndarray) -> int:
    """The mode to run for one observation: the network's, replaced if the shield forbids it."""
    a = network_mode(p, obs)
    if not bool(p["shielded"]):
        return a
    q = shield_state(p, obs)
    if p["allowed"][q][a] or p["strategy"][q] < 0:
        return a
    return p["strategy"][q]
