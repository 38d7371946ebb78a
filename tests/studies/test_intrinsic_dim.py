"""Random-subspace training (Sec. II.C): recovers a solution iff d is large enough."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from opsrl.errors import ConfigError
from opsrl.results.studies import IntrinsicDimResult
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


def test_jax_intrinsic_dim_study_runs_and_resumes(tmp_path: Path) -> None:
    """``trainer: jax``: one job per d trains both seeds as one program; each seed's result is
    the evaluation of its own policy; a rerun trains nothing; the tables and report render."""
    from opsrl.agents import jax_ppo
    from opsrl.agents.evaluate import evaluate
    from opsrl.studies.intrinsic_dim import EVAL_SEED, Preset, intrinsic_dim, jobs_for

    pr = Preset(dims=(5, 2000), timesteps=24 * 64, seeds=2, episodes=5)
    out = tmp_path / "idim"
    res = intrinsic_dim("stationkeep", pr, out, obs_models=("ldr",), workers=2, progress=False,
                        trainer="jax")  # fmt: skip
    rows = jobs_for("stationkeep", pr, out, ("ldr",), "jax", "auto")
    assert len(rows) == 3 and all(j.config["seeds"] == [0, 1] for *_, j in rows)
    r = res.obs_models["ldr"]
    assert r.projections == {"5": "dense", "2000": "fastfood"}  # D * 2000 > 2^22
    for om, d, job in rows:
        rec = json.loads((out / "jobs" / f"{job.id}.json").read_text())["result"]
        assert [s["seed"] for s in rec["per_seed"]] == [0, 1] and rec["D"] == r.D
        run = Path(job.context["run_dir"])
        sub = json.loads((run / "results.json").read_text()).get("subspace")
        assert (sub is None) == (d is None) and (d is None or sub["d"] == d)
        _, pol = jax_ppo.load_run(run / "seed_1")
        ev = evaluate(pol, "stationkeep", episodes=5, ic="random", obs_model=om, seed=EVAL_SEED)
        assert ev.mean == rec["per_seed"][1]["mean"]
    base = r.per_seed["None"]
    np.testing.assert_allclose(r.baseline.mean, np.mean([s["mean"] for s in base]))
    assert [c.d for c in r.curve] == [5, 2000]
    saved = json.loads((out / "results.json").read_text())
    assert saved == res.to_json() and IntrinsicDimResult.from_json(saved) == res
    assert all((out / f).exists() for f in ("results.json", "table6.md", "fig14.png"))
    mtimes = {str(p): p.stat().st_mtime_ns for p in (out / "runs").rglob("policy.safetensors")}
    assert len(mtimes) == 6
    res2 = intrinsic_dim("stationkeep", pr, out, obs_models=("ldr",), workers=2,
                         progress=False, trainer="jax")  # fmt: skip
    assert res2 == res
    after = {str(p): p.stat().st_mtime_ns for p in (out / "runs").rglob("policy.safetensors")}
    assert after == mtimes  # nothing trained again
    from opsrl.report import intrinsic_dim_html

    html = intrinsic_dim_html(res)
    assert "ldr" in html and f"{r.D:,}" in html


def test_cli_wiring_of_the_trainer_and_projection(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """``opsrl study intrinsic-dim`` defaults to the jax trainer and passes --projection on;
    ``opsrl train --subspace-dim`` needs --trainer jax."""
    from opsrl import cli
    from opsrl.studies import intrinsic_dim as idim

    args = cli.build_parser().parse_args(
        ["study", "intrinsic-dim", "--task", "stationkeep", "--out", "x"]
    )
    assert (args.trainer, args.projection) == ("jax", "auto")
    seen: dict[str, object] = {}
    real = idim.intrinsic_dim

    def fake(task: str, preset: str, out: Path, **kw: object) -> None:
        seen.update(kw, task=task)
        (Path(out) / "table6.md").write_text("t")

    monkeypatch.setattr(idim, "intrinsic_dim", fake)
    argv = ["study", "intrinsic-dim", "--task", "stationkeep", "--out", str(tmp_path),
            "--trainer", "sb3", "--projection", "dense"]  # fmt: skip
    assert cli.main(argv) == 0
    assert seen["trainer"] == "sb3" and seen["projection"] == "dense"
    assert cli.main(["train", "--subspace-dim", "3", "--out", str(tmp_path / "r")]) == 2
    with pytest.raises(ConfigError):
        real("stationkeep", "quick", tmp_path / "s", trainer="sb3", projection="fastfood")
