"""The job runner on a real Ray cluster started as a new user starts one (``ray start``).

Ray 2.60's ``ray start --head`` turns token authentication on when a token exists (here: one
generated in a temporary HOME, as any local ``ray.init()`` leaves in ``~/.ray/auth_token``);
a driver given the address joins only in token mode. The runner joins such a cluster as it
is (no ``RAY_AUTH_MODE`` set), keeps a study going when a worker node is killed mid-study
(its jobs are retried on the head), and records every job once.

Everything listens on this machine only: the nodes are given 127.0.0.1 (Ray advertises the
host's own address for them, which the kernel routes over loopback). Teardown kills exactly
the processes these tests started (found by a marker in their environment), not every Ray
process of the machine as ``ray stop --force`` would.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

RAY = Path(sys.executable).with_name("ray")
ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(not RAY.exists(), reason="needs Ray's `ray` command")

DRIVER = """
import json, sys
from opsrl.errors import ConfigError
from opsrl.studies.runner import Job, run_study
d, address, n, s = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
jobs = [Job("tests.studies.runner_jobs:on_node", {"x": i, "dir": d, "s": s}) for i in range(n)]
try:
    res = run_study(jobs, d + "/study", backend="ray", address=address, progress=False)
except ConfigError as e:
    print("error:", e)
else:
    print(json.dumps({"results": len(res.results), "failed": len(res.failed), "ran": res.ran}))
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _processes() -> dict[int, tuple[int, int, str]]:
    """pid -> (parent pid, process group, command name) of every process (from /proc)."""
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            comm = stat[stat.index("(") + 1 : stat.rindex(")")]
            fields = stat[stat.rindex(")") + 2 :].split()
            out[int(d.name)] = (int(fields[1]), int(fields[2]), comm)
    return out


def _descendants(pid: int) -> dict[int, str]:
    """Every process below ``pid`` or in its process group (``start_new_session``): pid ->
    command name."""
    procs = _processes()
    found = {p: comm for p, (_, group, comm) in procs.items() if group == pid and p != pid}
    todo = [pid, *found]
    while todo:
        p = todo.pop()
        for child, (parent, _, comm) in procs.items():
            if parent == p and child not in found:
                found[child] = comm
                todo.append(child)
    return found


def _marked(temp: Path) -> list[int]:
    """Processes started by these tests: their environment holds ``OPSRL_RAY_TEST=<temp>``
    or HOME=<temp>/home (Ray's agents keep only some variables)."""
    needles = {f"OPSRL_RAY_TEST={temp}".encode(), f"HOME={temp / 'home'}".encode()}
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                if needles & set((d / "environ").read_bytes().split(b"\0")):
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids


def _kill(pids: list[int]) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@dataclass
class Cluster:
    """A head node started with ``ray start --head`` in a temporary HOME and temp dir."""

    address: str
    env: dict[str, str]
    """The user's environment: HOME with the token, no RAY_AUTH_MODE."""
    temp: Path

    def start_worker_node(self, log: Path) -> subprocess.Popen[bytes]:
        """``ray start --address`` (1 CPU, blocking); RAY_AUTH_MODE=token, as Ray asks."""
        cmd = [str(RAY), "start", "--address", self.address, "--num-cpus", "1", "--block"]
        cmd += ["--disable-usage-stats"]
        env = {**self.env, "RAY_AUTH_MODE": "token"}
        with open(log, "wb") as f:
            proc = subprocess.Popen(cmd, env=env, stdout=f, stderr=subprocess.STDOUT,
                                    start_new_session=True)  # fmt: skip
        t0 = time.monotonic()
        while b"Ray runtime started" not in log.read_bytes():
            assert proc.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() - t0 < 120, "the worker node did not start"
            time.sleep(0.5)
        return proc

    def driver(self, d: Path, n: int, s: float) -> list[str]:
        """A study of ``n`` jobs of ``s`` seconds on this cluster, recorded under ``d``."""
        return [sys.executable, "-c", DRIVER, str(d), self.address, str(n), str(s)]


@pytest.fixture(scope="module")
def cluster() -> Iterator[Cluster]:
    temp = Path(tempfile.mkdtemp(prefix="opsrl-ray-"))  # short: Ray's socket paths are long
    home = temp / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_AUTH", "RAY_ADDRESS"))}
    env.update(
        HOME=str(home),
        OPSRL_RAY_TEST=str(temp),
        RAY_USAGE_STATS_ENABLED="0",
        PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "src")]),
    )
    # the token a local ray.init() leaves behind (~/.ray/auth_token)
    subprocess.run([str(RAY), "get-auth-token", "--generate"], env=env, check=True,
                   capture_output=True, timeout=60)  # fmt: skip
    port = _free_port()
    head = [str(RAY), "start", "--head", "--port", str(port), "--node-ip-address", "127.0.0.1"]
    head += ["--num-cpus", "1", "--temp-dir", str(temp / "ray"), "--include-dashboard", "false"]
    head += ["--disable-usage-stats"]
    try:
        out = subprocess.run(head, env=env, capture_output=True, text=True, timeout=120,
                             start_new_session=True)  # fmt: skip
        if out.returncode != 0:
            pytest.skip(f"ray start --head fails here: {out.stderr[-1000:]}")
        assert "Token authentication is enabled" in out.stderr + out.stdout
        yield Cluster(f"127.0.0.1:{port}", env, temp)
    finally:
        for _ in range(3):  # the nodes' processes, then workers orphaned by a dead raylet
            _kill(_marked(temp))
            time.sleep(1)
        assert not _marked(temp)


def test_the_runner_joins_a_token_cluster_as_started(cluster: Cluster, tmp_path: Path) -> None:
    """No RAY_AUTH_MODE set (a plain ``ray.init(address=...)`` fails with InvalidAuthToken
    here): the runner finds the token and the study runs on the cluster."""
    cmd = cluster.driver(tmp_path, 3, 0.0)
    t0 = time.monotonic()
    out = subprocess.run(cmd, cwd=ROOT, env=cluster.env, capture_output=True, text=True,
                         timeout=180)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["results"] == 3 and res["failed"] == 0 and len(set(res["ran"])) == 3
    recs = [json.loads(p.read_text()) for p in (tmp_path / "study" / "jobs").glob("*.json")]
    assert sorted(r["result"]["y"] for r in recs) == [0, 1, 4]
    print(f"study of 3 jobs on the cluster: {time.monotonic() - t0:.1f} s")


@pytest.mark.slow
def test_a_study_survives_a_killed_worker_node(cluster: Cluster, tmp_path: Path) -> None:
    """A worker node (``ray start --address``) dies mid-study: its jobs run again on the head,
    every job is recorded once, none failed; a driver without the token stops with one
    message saying what to set."""
    t0 = time.monotonic()
    node = cluster.start_worker_node(tmp_path / "worker-node.log")
    raylet = [p for p, comm in _descendants(node.pid).items() if comm == "raylet"]
    assert len(raylet) == 1, _descendants(node.pid)
    n = 8
    started = tmp_path / "started.log"  # written by the jobs

    def lines() -> list[tuple[int, int, int]]:
        text = started.read_text() if started.exists() else ""
        return [(int(a), int(b), int(c)) for a, b, c in (ln.split() for ln in text.splitlines())]

    study = tmp_path
    cmd = cluster.driver(study, n, 3.0)
    drv = subprocess.Popen(cmd, cwd=ROOT, env=cluster.env, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        while not any(ppid == raylet[0] for _, _, ppid in lines()):
            assert drv.poll() is None, drv.communicate()[1][-3000:]
            assert time.monotonic() - t0 < 180, "no job ran on the worker node"
            time.sleep(0.2)
        on_worker = {x for x, _, ppid in lines() if ppid == raylet[0]}
        _kill([node.pid, *_descendants(node.pid)])  # the node is lost, jobs and all
        node.wait(timeout=30)
        _kill(list(_descendants(node.pid)))  # its agents, had one been forking at that moment
        out, err = drv.communicate(timeout=300)
    finally:
        if drv.poll() is None:
            drv.kill()
    res = json.loads(out.strip().splitlines()[-1])
    assert res["results"] == n and res["failed"] == 0, err[-3000:]
    assert len(res["ran"]) == len(set(res["ran"])) == n  # each job recorded once
    jobs = sorted((study / "study" / "jobs").glob("*"))
    assert len(jobs) == n and not [p for p in jobs if p.name.endswith(".failed.json")]
    assert sorted(json.loads(p.read_text())["result"]["y"] for p in jobs) == [
        x**2 for x in range(n)
    ]
    runs = [x for x, _, _ in lines()]
    for x in on_worker:  # started on the lost node, then again on the head
        assert runs.count(x) == 2
    print(f"study of {n} jobs, worker node killed: {time.monotonic() - t0:.1f} s")

    # without the token (another HOME) the runner stops with one message saying what to set
    env = {**cluster.env, "HOME": str(tmp_path)}
    out2 = subprocess.run(cluster.driver(tmp_path / "x", 1, 0.0), cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=180)  # fmt: skip
    msg = out2.stdout.strip().splitlines()[-1]
    assert msg.startswith("error: address") and "RAY_AUTH_MODE=token" in msg, out2.stderr[-2000:]
