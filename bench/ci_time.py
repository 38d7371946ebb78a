"""Wall time of CI from a fresh clone: ``bash .ci/run`` (install, lint, tests, docs), timed.

    python bench/ci_time.py [--repo .] [--out bench/results/ci_time.json]

Clones ``--repo`` (its committed HEAD) into a temporary directory, runs ``bash .ci/run`` there
with the output streamed to ``--log``, and records the total wall time, the
exit status, pytest's own summary lines (tests passed and their seconds, for ``make test`` and
the docs' tests) and the load average before and after. The project's budget for the default
test run is 15 minutes on a 2-core machine: quote it with the load, a shared machine is slower.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from startup import machine

SUMMARY = re.compile(r"^=*\s*(\d+ passed.*in ([\d.]+)s.*?)\s*=*$")


def main() -> None:
    """Clone, run CI, write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repo", default=".", help="repository to clone (default: %(default)s)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "ci_time.json"),
                    help="the JSON written (default: %(default)s)")  # fmt: skip
    ap.add_argument("--log", default=str(Path(tempfile.gettempdir()) / "opsrl-ci.log"),
                    help="CI's output (default: %(default)s)")  # fmt: skip
    args = ap.parse_args()
    head = subprocess.run(["git", "-C", args.repo, "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()  # fmt: skip
    out = Path(args.out)
    log = Path(args.log)
    with tempfile.TemporaryDirectory(prefix="opsrl-ci-") as tmp:
        clone = Path(tmp) / "opsrl"
        subprocess.run(["git", "clone", "-q", args.repo, str(clone)], check=True)
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        with log.open("w") as f:
            rc = subprocess.run(["bash", ".ci/run"], cwd=clone, stdout=f,
                                stderr=subprocess.STDOUT).returncode  # fmt: skip
        wall = time.perf_counter() - t0
    lines = [m.group(1) for ln in log.read_text().splitlines() if (m := SUMMARY.match(ln))]
    seconds = [float(m.group(2)) for ln in log.read_text().splitlines() if (m := SUMMARY.match(ln))]
    doc = {
        "machine": machine(),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": "git clone . DIR && cd DIR && bash .ci/run",
        "rows": [  # the docs' Benchmarks page shows a row's plain fields and its figures
            {
                "commit": head,
                "rc": rc,
                "figures": {
                    "CI wall_s": wall,
                    "make test: pytest s": seconds[0] if seconds else None,
                    "make docs: pytest s": seconds[1] if len(seconds) > 1 else None,
                    "load_1min_before": load0,
                    "load_1min_after": os.getloadavg()[0],
                },
                "pytest": {
                    "make test": lines[0] if lines else None,
                    "make docs": lines[1] if len(lines) > 1 else None,
                },
            }
        ],
    }
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps({k: v for k, v in doc.items() if k != "machine"}, indent=1))


if __name__ == "__main__":
    main()
