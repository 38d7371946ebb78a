"""Paper Table 4 as recorded data: run one ``opsrl compare`` (timed) and keep its results.

The docs' results page renders Table 4 from these files (``<!-- opsrl: table4 NAME -->`` in
``docs/results/table4.md``, through the same :class:`opsrl.results.compare.CompareResult` that
writes ``table4.md``), so no figure of a comparison is typed by hand.

    python bench/table4.py NAME -- --task leo --preset paper --out runs/leo-paper [...]
    python bench/table4.py NAME --record DIR

The first form runs ``opsrl compare`` with the options after ``--`` (``--no-progress`` added)
in a subprocess and times it: wall seconds and the load average before and after (the
machine may be shared: say so where the figure is quoted). A compare directory resumes, so a
rerun of an interrupted command finishes it; its wall time is then that of the last call
only, and the file says so. The second form records a finished compare directory without
running anything (its wall time is unknown: ``null``; its date is when its ``results.json``
was written).

Writes ``bench/results/table4/NAME.json``: machine (lscpu model, AVX2 / AVX-512), date,
command, wall seconds, load, and the directory's ``results.json`` as it is.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))
from startup import OPSRL, machine

RESULTS = Path(__file__).parent / "results" / "table4"


def run_compare(options: list[str]) -> tuple[Path, dict[str, Any]]:
    """Run ``opsrl compare OPTIONS --no-progress``; its out directory and timing."""
    if "--out" not in options:
        raise SystemExit("the compare options need --out DIR")
    out = Path(options[options.index("--out") + 1])
    resumed = (out / "compare.json").exists()
    cmd = [OPSRL, "compare", *options, "--no-progress"]
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall = time.perf_counter() - t0
    # no CPU seconds: the compare's pool workers are children of a forkserver that nobody
    # waits for, so RUSAGE_CHILDREN would miss most of the work
    timing = {
        "wall_s": wall,
        "load_1min_before": load0,
        "load_1min_after": os.getloadavg()[0],
        "resumed": resumed,
    }
    return out, {"command": "opsrl " + " ".join(cmd[1:]), **timing}


def main() -> None:
    """Parse the command line, run or record, write the JSON."""
    argv = sys.argv[1:]
    options = argv[argv.index("--") + 1 :] if "--" in argv else []
    own = argv[: argv.index("--")] if "--" in argv else argv
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("name", help="the record's name: bench/results/table4/NAME.json")
    ap.add_argument("--record", metavar="DIR", help="record a finished compare directory")
    ap.add_argument("--note", default="", help="a line on the conditions (load, what ran beside)")
    args = ap.parse_args(own)
    if (args.record is None) == (not options):
        raise SystemExit("give compare options after -- or --record DIR (one of them)")
    if args.record is not None:
        out, timing = Path(args.record), {"command": None, "wall_s": None}
    else:
        out, timing = run_compare(options)
    path = out / "results.json"
    results = json.loads(path.read_text())
    finished = datetime.datetime.fromtimestamp(path.stat().st_mtime, datetime.UTC)
    doc = {
        "machine": machine(),
        "date": finished.isoformat(timespec="seconds"),  # when results.json was written
        **timing,
        "note": args.note,
        "results": results,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{args.name}.json"
    path.write_text(json.dumps(doc) + "\n")
    wall = timing["wall_s"]
    print(f"{path}: {results['task']} {results['preset']}, seeds {results['seeds']}, "
          f"wall {'-' if wall is None else f'{wall:.0f} s'}")  # fmt: skip


if __name__ == "__main__":
    main()
