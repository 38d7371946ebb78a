"""Intrinsic dimension of the learnt policies (paper Sec. II.C and V.D, Table 6, Fig. 14).

Random-subspace PPO (Li et al. 2018): the network's D parameters are
``theta = theta0 + P theta_d`` with ``theta0`` the (seeded) initialisation and ``P`` a fixed
random D x d matrix with orthonormal columns (QR of a seeded Gaussian matrix); only the d
entries of ``theta_d`` (zero at the start) are trained. :class:`Subspace` does this for any
torch module (its parameters become plain tensors recomputed from ``theta_d``);
:class:`SubspacePolicy` is stable-baselines3's ``MlpPolicy`` wrapped that way, so PPO's own
update trains ``theta_d``. ``P`` is regenerated from its seed, never stored (D x d floats).

The study sweeps d next to the full network (the baseline, 100 %), evaluates every trained
policy on 100 random ICs (seeds 1000, ...) and reports ``d_int90`` = the smallest d whose mean
reward (over seeds) reaches 90 % of the baseline's. Two trainers:

* ``jax`` (default): one study job per (observation model, d) trains all its seeds as one
  program (:func:`opsrl.agents.jax_ppo.train_members` with ``subspace_dim``: theta0 is the
  seed's usual initialisation, P drawn from the seed's key; ``projection`` ``dense`` (QR, as
  here), ``fastfood`` (Li et al.'s O(D) transform) or ``auto``: dense while D * d <= 2^20);
  its run directory ``runs/<job id>/seed_<s>/`` holds each seed's materialised policy
  (:func:`train_subspace_jax`);
* ``sb3``: one job per (observation model, d, seed), stable-baselines3 with
  :class:`SubspacePolicy` (:func:`train_subspace`; dense projection only).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy

from opsrl.agents import subspace
from opsrl.errors import ConfigError
from opsrl.results.base import plain
from opsrl.results.studies import (
    INTRINSIC_DIM_SCHEMA,
    IntrinsicDimResult,
    MeanStd,
    ObsModelResult,
    SubspacePoint,
)
from opsrl.studies.runner import Job, run_study
from opsrl.tasks.base import EVAL_SEED, get_task

SCHEMA = INTRINSIC_DIM_SCHEMA
JOB_FN = "opsrl.studies.intrinsic_dim:train_subspace"
JAX_FN = "opsrl.studies.intrinsic_dim:train_subspace_jax"
TRAINERS = ("jax", "sb3")

# Paper Table 6 (d_int90).
PAPER_TABLE6 = {
    "stationkeep ldr (simple obs)": "2,000",
    "stationkeep error_vector (semi-obs)": "> 10,000",
    "stationkeep full (full obs)": ">> 10,000",
    "LEO attitude management": "~1,000-3,500",
    "CIFAR-10": "2,900-9,000",
    "Humanoid": "700",
    "Atari Pong": "6,000",
}


def projection(n_params: int, d: int, seed: int) -> torch.Tensor:
    """A D x d matrix with orthonormal columns.

    :func:`opsrl.agents.subspace.dense_projection_torch`, the sb3 trainer's draw.
    """
    t: torch.Tensor = subspace.dense_projection_torch(n_params, d, seed)
    return t


class Subspace(torch.nn.Module):
    """Re-parameterises ``module``'s parameters as ``theta0 + P theta_d`` (Sec. II.C).

    After construction ``module`` has no parameters of its own: its weights are tensors set
    by :meth:`materialize` (call it before every forward pass); ``theta_d`` is the only
    trainable parameter. ``theta0`` (a buffer, saved) is the module's weights at wrap time.
    """

    def __init__(self, module: torch.nn.Module, d: int, seed: int) -> None:
        super().__init__()
        self._slots: list[tuple[torch.nn.Module, str, torch.Size]] = []
        flat = []
        for mod in list(module.modules()):
            for name, p in list(mod._parameters.items()):
                if p is None:
                    continue
                self._slots.append((mod, name, p.shape))
                flat.append(p.detach().reshape(-1))
                del mod._parameters[name]
                setattr(mod, name, p.detach().clone())
        self.theta0: torch.Tensor
        self.P: torch.Tensor
        self.register_buffer("theta0", torch.cat(flat))
        self.n_params = int(self.theta0.numel())
        self.seed = int(seed)
        self.register_buffer("P", projection(self.n_params, d, seed), persistent=False)
        self.theta_d = torch.nn.Parameter(torch.zeros(d))

    def materialize(self) -> None:
        """Set the wrapped module's weights to ``theta0 + P theta_d`` (differentiably)."""
        theta = self.theta0 + subspace.project((self.P,), self.theta_d, self.n_params)
        i = 0
        for mod, name, shape in self._slots:
            n = math.prod(shape)
            setattr(mod, name, theta[i : i + n].view(shape))
            i += n


class SubspacePolicy(ActorCriticPolicy):
    """stable-baselines3's MLP actor-critic trained in a random d-dimensional subspace.

    Extra keyword arguments: ``subspace_dim`` (d) and ``subspace_seed`` (of P).
    """

    def __init__(self, *args: Any, subspace_dim: int, subspace_seed: int = 0, **kw: Any) -> None:
        self._sub_args = (int(subspace_dim), int(subspace_seed))
        super().__init__(*args, **kw)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        inner = torch.nn.ModuleDict(
            {k: getattr(self, k) for k in ("mlp_extractor", "action_net", "value_net")}
        )
        for k in ("mlp_extractor", "action_net", "value_net"):
            delattr(self, k)
        self.subspace = Subspace(inner, *self._sub_args)
        for k in ("mlp_extractor", "action_net", "value_net"):
            object.__setattr__(self, k, inner[k])  # reachable, but not registered twice
        self.optimizer = self.optimizer_class(  # type: ignore[call-arg]
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def forward(self, obs: Any, deterministic: bool = False) -> Any:
        """SB3's forward with the subspace weights materialised first."""
        self.subspace.materialize()
        return super().forward(obs, deterministic)

    def evaluate_actions(self, obs: Any, actions: Any) -> Any:
        """SB3's evaluate_actions (the PPO loss) on the subspace weights."""
        self.subspace.materialize()
        return super().evaluate_actions(obs, actions)

    def get_distribution(self, obs: Any) -> Any:
        """SB3's action distribution on the subspace weights."""
        self.subspace.materialize()
        return super().get_distribution(obs)

    def predict_values(self, obs: Any) -> Any:
        """SB3's value estimate on the subspace weights."""
        self.subspace.materialize()
        return super().predict_values(obs)


@dataclass(frozen=True)
class Preset:
    """Budget of an intrinsic-dimension study."""

    dims: tuple[int, ...]
    """Subspace dimensions d swept."""
    timesteps: int
    """Decisions per training run (subspace and baseline alike)."""
    seeds: int = 3
    """Seeds per d (paper: 3)."""
    episodes: int = 100
    """Evaluation episodes on random ICs (paper: 100)."""


PRESETS = {
    "quick": Preset((10, 100, 1000), 100_000, seeds=2),
    "paper": Preset((10, 30, 100, 300, 1000, 2000, 3000, 5000), 1_000_000, seeds=3),
}


def train_subspace(cfg: dict[str, Any]) -> dict[str, Any]:
    """Study job (sb3): PPO in a d-dimensional subspace (``d`` None: the full network), evaluated.

    ``cfg``: ``train`` (TrainConfig fields), ``d``, ``episodes``.
    """
    from stable_baselines3 import PPO

    from opsrl.agents.evaluate import evaluate
    from opsrl.agents.policy import SB3Policy
    from opsrl.agents.ppo import make_vec_env
    from opsrl.config import from_dict

    tc = from_dict(cfg["train"], source="intrinsic-dim job")
    torch.distributions.Distribution.set_default_validate_args(False)
    venv = make_vec_env(tc)
    policy: Any = "MlpPolicy"
    pk: dict[str, Any] = {"net_arch": list(tc.net_arch)}
    if cfg["d"] is not None:
        policy = SubspacePolicy
        pk.update(subspace_dim=int(cfg["d"]), subspace_seed=tc.seed)
    model = PPO(
        policy, venv, learning_rate=tc.learning_rate, n_steps=tc.n_steps,
        batch_size=tc.batch_size, n_epochs=tc.n_epochs, gamma=tc.gamma,
        gae_lambda=tc.gae_lambda, clip_range=tc.clip_range, ent_coef=tc.ent_coef,
        vf_coef=tc.vf_coef, max_grad_norm=tc.max_grad_norm, policy_kwargs=pk, seed=tc.seed,
        device="cpu", verbose=0,
    )  # fmt: skip
    n_total = sum(p.numel() for p in model.policy.parameters())
    sub: Any = getattr(model.policy, "subspace", None)
    n_params = int(sub.n_params) if sub is not None else n_total
    model.learn(tc.timesteps)
    venv.close()
    res = evaluate(SB3Policy(model), tc.task, episodes=int(cfg["episodes"]), ic="random",
                   obs_model=tc.obs_model, seed=EVAL_SEED)  # fmt: skip
    return {"mean": res.mean, "std": res.std, "failure_rate": res.failure_rate,
            "D": int(n_params), "trained_params": int(n_total)}  # fmt: skip


def train_subspace_jax(cfg: dict[str, Any]) -> dict[str, Any]:
    """Study job: all seeds of one d as one jax program (``d`` None: the full network).

    ``cfg``: ``train`` (TrainConfig fields), ``seeds``, ``d``, ``projection``, ``episodes``
    and ``run_dir``. Returns ``per_seed`` (seed, mean, std, failure_rate of the evaluation on
    random ICs), ``D``, the ``projection`` used (None for the full network) and the program's
    wall / compile seconds.
    """
    from opsrl.agents import jax_ppo, trainers
    from opsrl.agents.evaluate import evaluate
    from opsrl.config import from_dict

    tc = from_dict(cfg["train"], source="intrinsic-dim job")
    configs = [tc.replace(seed=int(s), trainer="jax") for s in cfg["seeds"]]
    run_dir = Path(cfg["run_dir"])
    d = cfg["d"]
    summary = jax_ppo.train_members(configs, run_dir, force=True, progress=False,
                                    subspace_dim=None if d is None else int(d),
                                    projection=cfg.get("projection") or "auto")  # fmt: skip
    per_seed = []
    for c, rel in zip(configs, jax_ppo.member_dirs(configs), strict=True):
        policy: Any = trainers.load_run(run_dir / rel if rel else run_dir).policy
        res = evaluate(policy, c.task, episodes=int(cfg["episodes"]), ic="random",
                       obs_model=c.obs_model, seed=EVAL_SEED)  # fmt: skip
        per_seed.append({"seed": c.seed, "mean": res.mean, "std": res.std,
                         "failure_rate": res.failure_rate})  # fmt: skip
    sub = summary.get("subspace")
    n_params = sum(int(np.prod(v.shape)) for v in policy.params.values())
    return {"per_seed": per_seed, "D": n_params, "projection": sub["projection"] if sub else None,
            "trained_params": int(d) if d is not None else n_params,
            "train_wall_s": summary["wall_s"],
            "compile_s": summary["timing"]["compile_s"]}  # fmt: skip


def d_int90(dims: list[int], means: list[float], baseline: float) -> int | None:
    """Smallest d whose mean reward reaches 90 % of the baseline (None: none does)."""
    level = baseline - 0.1 * abs(baseline)
    for d, m in sorted(zip(dims, means, strict=True)):
        if m >= level:
            return int(d)
    return None


def jobs_for(
    task: str, pr: Preset, out: Path, obs_models: tuple[str, ...], trainer: str, projection: str
) -> list[tuple[str, int | None, Job]]:
    """(observation model, d, job) of the sweep; d None is the full network.

    ``jax``: one job per (observation model, d), all seeds inside (its run directory under
    ``out/runs/``; the projection is part of a subspace job's identity). ``sb3``: one job per
    (observation model, d, seed), as before the jax trainer existed.
    """
    from opsrl.config import TrainConfig

    rows: list[tuple[str, int | None, Job]] = []
    for om in obs_models:
        for d in (None, *pr.dims):
            if trainer == "jax":
                tc = TrainConfig(task=task, obs_model=om, timesteps=pr.timesteps, seed=0,
                                 trainer="jax")  # fmt: skip
                conf = {"trainer": "jax", "train": tc.to_dict(), "seeds": list(range(pr.seeds)),
                        "d": d, "projection": None if d is None else projection,
                        "episodes": pr.episodes}  # fmt: skip
                run_dir = str(out / "runs" / Job(JAX_FN, conf).id)
                rows.append((om, d, Job(JAX_FN, conf, {"run_dir": run_dir})))
                continue
            for seed in range(pr.seeds):
                tc = TrainConfig(task=task, obs_model=om, timesteps=pr.timesteps, seed=seed)
                conf = {"train": tc.to_dict(), "d": d, "episodes": pr.episodes}
                rows.append((om, d, Job(JOB_FN, conf)))
    return rows


def _seed_results(rows: list[tuple[str, int | None, Job]], found: dict[str, Any]) -> Any:
    """(observation model, d) -> the per-seed results (a jax job's ``per_seed``, else jobs)."""
    per: dict[tuple[str, int | None], list[dict[str, Any]]] = {}
    for om, d, j in rows:
        r = found[j.id]
        per.setdefault((om, d), []).extend(r["per_seed"] if "per_seed" in r else [r])
    return per


def intrinsic_dim(
    task: str,
    preset: str | Preset,
    out: Path,
    *,
    obs_models: tuple[str, ...] | None = None,
    backend: str = "local",
    address: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    trainer: str = "jax",
    projection: str = "auto",
) -> IntrinsicDimResult:
    """Run (or resume) the sweep into ``out``: results.json, table6.md, fig14.png.

    ``obs_models`` default: the task's ``presets.intrinsic_dim_obs_models`` (stationkeeping
    ``full``, ``error_vector`` and ``ldr``; LEO ``ldr``).
    ``trainer``: ``jax`` (default; ``projection`` ``auto``, ``dense`` or ``fastfood``) or
    ``sb3`` (dense projection only).
    """
    from opsrl.agents.jax_ppo import PROJECTIONS

    if isinstance(preset, str) and preset not in PRESETS:
        raise ConfigError("preset", preset, f"choose one of {sorted(PRESETS)}")
    if trainer not in TRAINERS:
        raise ConfigError("trainer", trainer, f"choose one of {list(TRAINERS)}")
    if projection not in PROJECTIONS or (trainer == "sb3" and projection == "fastfood"):
        raise ConfigError("projection", projection,
                          "choose auto, dense or fastfood (sb3: auto or dense)")  # fmt: skip
    pr = PRESETS[preset] if isinstance(preset, str) else preset
    if obs_models is None:
        obs_models = get_task(task).study_presets().intrinsic_dim_obs_models
    out = Path(out)
    rows = jobs_for(task, pr, out, obs_models, trainer, projection)
    res = run_study([j for *_, j in rows], out, backend=backend, address=address,
                    workers=workers, progress=progress)  # fmt: skip
    res.raise_if_failed()
    seeds = _seed_results(rows, res.results)
    per: dict[str, ObsModelResult] = {}
    for om in obs_models:
        base = [r["mean"] for r in seeds[(om, None)]]
        curve = []
        for d in pr.dims:
            ms = [r["mean"] for r in seeds[(om, d)]]
            curve.append(SubspacePoint(d, float(np.mean(ms)), float(np.std(ms))))
        D = next(res.results[j.id]["D"] for o, d, j in rows if o == om)
        bm = float(np.mean(base))
        projections = None
        if trainer == "jax":
            projections = {str(d): res.results[j.id]["projection"]
                           for o, d, j in rows if o == om and d is not None}  # fmt: skip
        per[om] = ObsModelResult(
            D=D,
            baseline=MeanStd(bm, float(np.std(base))),
            curve=curve,
            d_int90=d_int90([int(c.d) for c in curve], [c.mean for c in curve], bm),
            per_seed={str(d): seeds[(om, d)] for d in (None, *pr.dims)},
            projections=projections,
        )
    results = IntrinsicDimResult(schema=SCHEMA, task=task, trainer=trainer,
                                 projection=projection, eval_seed=EVAL_SEED,
                                 preset_values=plain(asdict(pr)), obs_models=per,
                                 paper_table6=dict(PAPER_TABLE6))  # fmt: skip
    (out / "results.json").write_text(json.dumps(results.to_json(), indent=1))
    (out / "table6.md").write_text(markdown(results))
    plot(results, out / "fig14.png")
    return results


def markdown(results: IntrinsicDimResult) -> str:
    """Our d_int90 per observation model beside the paper's Table 6."""
    lines = ["| problem | D | baseline reward | d_int90 (ours) |", "|---|---|---|---|"]
    for om, d in results.obs_models.items():
        di = d.d_int90
        cell = f"{di:,}" if di is not None else f"> {d.largest_d:,}"
        lines.append(f"| {results.task} {om} | {d.D:,} | {d.baseline.mean:.4f} "
                     f"| {cell} |")  # fmt: skip
    lines += ["", "| paper Table 6 | d_int90 |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in results.paper_table6.items()]
    return "\n".join(lines) + "\n"


def plot(results: IntrinsicDimResult, path: Path) -> None:
    """Fig. 14: reward vs d (1 sigma band) with the 100 % and 90 % baseline lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    per = results.obs_models
    fig, axes = plt.subplots(1, len(per), figsize=(4 * len(per), 3.4), squeeze=False)
    for ax, (om, d) in zip(axes[0], per.items(), strict=True):
        x = np.array([c.d for c in d.curve], float)
        m = np.array([c.mean for c in d.curve])
        s = np.array([c.std for c in d.curve])
        ax.fill_between(x, m - s, m + s, alpha=0.3)
        ax.plot(x, m, "o-")
        b = d.baseline.mean
        ax.axhline(b, color="g", ls="--", label="baseline")
        ax.axhline(b - 0.1 * abs(b), color="y", ls="--", label="90 %")
        ax.set_xscale("log")
        ax.set_xlabel("subspace dimension d")
        ax.set_ylabel("evaluated reward")
        ax.set_title(f"{results.task} {om}: d_int90 = {d.d_int90}", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
