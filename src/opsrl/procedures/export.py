"""``opsrl export``: a trained policy and its shield as plain arrays (and ONNX) for onboard use.

The exported network is an MLP given as ``(W, b)`` layers and an activation name, so any
trainer's policy plugs in: :func:`export_run` loads the run through
:func:`opsrl.agents.trainers.load_run` and asks it for its network
(:meth:`~opsrl.agents.trainers.LoadedRun.network`, each trainer's ``network``);
:func:`mlp_from_sb3` and :func:`mlp_from_jax` give the same ``MLP`` from a model or arrays.
The shield table (Fig. 2) travels with it: its abstraction's variables as observation
readouts (:meth:`~opsrl.tasks.observation.ObservationModels.readout_matrix`) and thresholds,
the allowed table and the strategy. :mod:`.onboard` runs it with numpy alone.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from opsrl.tasks.base import ConfigError, Params, Task

FORMAT = "opsrl-onboard/1"


@dataclass(frozen=True)
class MLP:
    """A feed-forward policy whose last layer's argmax is the mode.

    ``layers`` is [(W (out, in), b (out,))], with ``activation`` between them.
    """

    layers: list[tuple[NDArray[np.float32], NDArray[np.float32]]]
    activation: str


def mlp_from_sb3(model: Any) -> MLP:
    """The deterministic policy of an SB3 PPO ``MlpPolicy``.

    Flatten, the policy branch ``mlp_extractor.policy_net`` (no shared layers), then
    ``action_net``.
    """
    from opsrl.agents.ppo import policy_layers

    return MLP(*policy_layers(model))


def mlp_from_jax(params: dict[str, Any]) -> MLP:
    """The deterministic policy of a ``--trainer jax`` run (:mod:`opsrl.agents.jax_policy`).

    Its ``"pi/k/w"`` arrays are (in, out) (``x @ w``); the MLP stores (out, in).
    """
    from opsrl.agents.jax_policy import policy_layers

    return MLP(*policy_layers(params))


def shield_arrays(shield: Any, task: Task, obs_model: str, params: Params) -> dict[str, Any]:
    """The shield as arrays (module docstring of :mod:`.onboard`)."""
    ab = shield.abstraction
    out: dict[str, Any] = {"shielded": np.array(True), "n_vars": np.array(len(ab.variables))}
    for j, v in enumerate(ab.variables):
        m, red, scale = task.observations.readout_matrix(obs_model, v.key, params)
        out[f"v{j}_M"] = m
        out[f"v{j}_reduce"] = np.array(red)
        out[f"v{j}_scale"] = np.array(scale)
        out[f"v{j}_thresholds"] = np.asarray(v.thresholds, dtype=np.float64)
    shape = tuple(len(v.labels) for v in ab.variables)
    lookup = np.empty(shape, dtype=np.int64)
    for idx in itertools.product(*(range(n) for n in shape)):
        labels = {v.name: v.labels[k] for v, k in zip(ab.variables, idx, strict=True)}
        lookup[idx] = ab.state_index(**labels)
    out["shield_lookup"] = lookup
    out["shield_allowed"] = np.asarray(shield.allowed, dtype=bool)
    out["shield_strategy"] = np.asarray(shield.strategy, dtype=np.int64)
    return out


def export_npz(path: Path, mlp: MLP, shield: dict[str, Any] | None, meta: dict[str, str]) -> None:
    """Write ``path`` (``np.savez``: plain arrays, no object arrays, loadable without pickle)."""
    arrays: dict[str, Any] = {
        "format": np.array(FORMAT),
        "activation": np.array(mlp.activation),
        "n_layers": np.array(len(mlp.layers)),
        **{f"meta_{k}": np.array(v) for k, v in meta.items()},
    }
    for i, (w, b) in enumerate(mlp.layers):
        arrays[f"W{i}"], arrays[f"b{i}"] = w, b
    arrays.update(shield or {"shielded": np.array(False), "n_vars": np.array(0)})
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def export_onnx(path: Path, mlp: MLP) -> None:
    """Write the network as an ONNX graph.

    ``obs`` (N, dim) float32 -> ``logits``, ``mode`` (N,) int64 (argmax). The shield stays
    in the npz (:func:`opsrl.procedures.onboard.act`).
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    nodes, inits = [], []
    x = "obs"
    for i, (w, b) in enumerate(mlp.layers):
        inits += [numpy_helper.from_array(w, f"W{i}"), numpy_helper.from_array(b, f"b{i}")]
        y = f"h{i}" if i < len(mlp.layers) - 1 else "logits"
        nodes.append(helper.make_node("Gemm", [x, f"W{i}", f"b{i}"], [f"z{i}"], transB=1))
        if i < len(mlp.layers) - 1:
            op = {"tanh": "Tanh", "relu": "Relu"}[mlp.activation]
            nodes.append(helper.make_node(op, [f"z{i}"], [y]))
        else:
            nodes.append(helper.make_node("Identity", [f"z{i}"], [y]))
        x = y
    nodes.append(helper.make_node("ArgMax", ["logits"], ["mode"], axis=1, keepdims=0))
    dim, n_out = mlp.layers[0][0].shape[1], mlp.layers[-1][0].shape[0]
    graph = helper.make_graph(
        nodes,
        "opsrl_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", dim])],
        [
            helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["N", n_out]),
            helper.make_tensor_value_info("mode", TensorProto.INT64, ["N"]),
        ],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def export_run(run: Path, out: Path, onnx_path: Path | None = None) -> dict[str, Any]:
    """Export a run directory's policy (and the shield its config names) to ``out``.

    Returns:
        What was written: paths, task, observation model, whether shielded.
    """
    from opsrl.agents.trainers import load_run
    from opsrl.procedures.plan import shield_for
    from opsrl.tasks.base import get_task

    loaded = load_run(Path(run))
    cfg = loaded.cfg
    mlp, trainer = MLP(*loaded.network()), f"{cfg.trainer}-ppo"
    task = get_task(cfg.task)
    params = task.params_type.nominal().replace(**cfg.task_params)
    shield, _ = shield_for(cfg.task, cfg.shield_file, cfg.shield_lambda if cfg.shield else None)
    arrays = shield_arrays(shield, task, cfg.obs_model, params) if shield is not None else None
    meta = {"task": cfg.task, "obs_model": cfg.obs_model, "trainer": trainer, "run": str(run)}
    for p in (out, onnx_path):
        if p is not None and Path(p).exists():
            raise ConfigError("out", str(p), "exists; opsrl export never overwrites a file")
    export_npz(Path(out), mlp, arrays, meta)
    if onnx_path is not None:
        export_onnx(Path(onnx_path), mlp)
    return {
        "npz": str(out),
        "onnx": str(onnx_path) if onnx_path else None,
        "task": cfg.task,
        "obs_model": cfg.obs_model,
        "shielded": shield is not None,
        "layers": [list(w.shape) for w, _ in mlp.layers],
    }
