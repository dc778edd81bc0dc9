"""Serial against two-worker ``rled sweep``, side by side in one script (not part of the suite).

``python -m benchmarks.sweep_scaling [--spec paper-robustness] [--samples 200] [--horizon 10] [--workers 2]``

Each side runs in its own fresh ``RLED_CACHE_DIR`` (set before the cluster starts, so the workers
inherit it), so both compile cold: until the simulator takes its numbers at run time (issue 14)
every sample compiles its own closed loops, and a warm cache for one side would be unfair.
The cluster's start-up is timed apart from the evaluation; the ratio is serial / cluster
evaluation time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
from pathlib import Path

from studies.sweep import load_spec, run_sweep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", default="paper-robustness")
    parser.add_argument("--samples", type=int, default=None)
    parser.add_argument("--horizon", type=float, default=None)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    spec = load_spec(args.spec).replace(samples=args.samples, horizon=args.horizon)
    results = {}
    with tempfile.TemporaryDirectory(prefix="rled_sweep_bench_") as tmp:
        for label, workers in (("serial", 0), (f"{args.workers}_workers", args.workers)):
            os.environ["RLED_CACHE_DIR"] = str(Path(tmp) / f"cache_{label}")
            outcome = run_sweep(spec, Path(tmp) / label, workers=workers, progress=False)
            results[label] = {"evaluate_s": outcome.evaluate_s, "cluster_start_s": outcome.cluster_start_s}
    serial, cluster = results["serial"], results[f"{args.workers}_workers"]
    report = {"spec": args.spec, "samples": outcome.samples, "horizon": spec.horizon, "laws": list(spec.laws),
              "machine": {"cpus": os.cpu_count(), "load_avg": os.getloadavg(), "platform": platform.platform()},
              **results, "speedup": serial["evaluate_s"] / cluster["evaluate_s"]}
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
