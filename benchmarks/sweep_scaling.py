"""Serial against two-worker ``rled sweep``, side by side in one script (not part of the suite).

``python -m benchmarks.sweep_scaling [--spec paper-robustness] [--samples 200] [--horizon 10] [--workers 2]``

Both sides use one fresh ``RLED_CACHE_DIR`` (set before anything compiles, inherited by the
cluster's workers). The serial side (``--workers 0``) runs first: it compiles each law's
parametric library once, before its first task (``prepare_s``, counted by the compiler calls
of this process); the cluster side then finds them in the cache (its workers install the shipped
bytes if their cache lacks them, and build their simulators once: ``worker_setup_s``). The
cluster's start-up and the workers' set-up are timed apart from the evaluation; the ratio is
serial / cluster evaluation time, and the ratio with the set-up included is printed beside it.
The load average is sampled every second during each side (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import threading
import time
from pathlib import Path


class LoadSampler:
    """The 1-minute load average every second while in use (min, mean, max)."""

    def __init__(self) -> None:
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append(os.getloadavg()[0])
            self._stop.wait(1.0)

    def __enter__(self) -> LoadSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def summary(self) -> dict[str, float]:
        s = self.samples or [float("nan")]
        return {"min": min(s), "mean": sum(s) / len(s), "max": max(s), "samples": len(s)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", default="paper-robustness")
    parser.add_argument("--samples", type=int, default=None)
    parser.add_argument("--horizon", type=float, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    parser.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="alternate the two sides in this many rounds of samples/rounds samples each "
        "(round r uses seed + r), so both see the same load on a shared machine",
    )
    parser.add_argument(
        "--keep",
        type=Path,
        default=None,
        help="copy both sweeps' output directories here (they are the preset's results)",
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="rled_sweep_bench_") as tmp:
        os.environ["RLED_CACHE_DIR"] = str(Path(tmp) / "cache")  # before codegen reads it
        import rled.codegen.compiler
        from rled.studies.sweep import load_spec, run_sweep

        compiles: list[str] = []
        real = rled.codegen.compiler._run_compiler

        def counting(cmd, what):  # type: ignore[no-untyped-def]
            compiles.append(what)
            return real(cmd, what)

        rled.codegen.compiler._run_compiler = counting
        spec = load_spec(args.spec).replace(samples=args.samples, horizon=args.horizon)
        per_round = spec.replace(samples=max(1, (spec.samples or 0) // args.rounds)) if args.rounds > 1 else spec
        results: dict[str, dict] = {}
        for r in range(args.rounds):
            round_spec = per_round.replace(seed=per_round.seed + r) if args.rounds > 1 else per_round
            for label, workers in (("serial", 0), (f"{args.workers}_workers", args.workers)):
                before = len(compiles)
                start = time.perf_counter()
                out = Path(tmp) / f"{label}_round{r}"
                with LoadSampler() as load:
                    outcome = run_sweep(round_spec, out, workers=workers, progress=False)
                side = results.setdefault(label, {"rounds": []})
                side["rounds"].append(
                    {
                        "samples": outcome.samples,
                        "evaluate_s": outcome.evaluate_s,
                        "cluster_start_s": outcome.cluster_start_s,
                        "worker_setup_s": outcome.worker_setup_s,
                        "prepare_s": outcome.prepare_s,
                        "libraries": outcome.libraries,
                        "libraries_compiled": outcome.libraries_compiled,
                        "compiler_calls_in_this_process": len(compiles) - before,
                        "total_wall_s": time.perf_counter() - start,
                        "load_avg_1min": load.summary(),
                        # a worker that compiled would add an entry (or a fresh record) to the shared cache
                        "cache_entries_after": sorted(
                            p.name for p in (Path(tmp) / "cache").iterdir() if not p.name.startswith(".")
                        ),
                    }
                )
                if args.keep:
                    shutil.copytree(out, args.keep / out.name)
        for side in results.values():
            rounds = side["rounds"]
            for key in (
                "evaluate_s",
                "cluster_start_s",
                "worker_setup_s",
                "prepare_s",
                "total_wall_s",
                "libraries_compiled",
                "compiler_calls_in_this_process",
                "samples",
            ):
                side[key] = sum(r[key] for r in rounds)
            side["load_avg_1min_mean"] = sum(r["load_avg_1min"]["mean"] for r in rounds) / len(rounds)
    serial, cluster = results["serial"], results[f"{args.workers}_workers"]
    report = {
        "spec": args.spec,
        "samples": serial["samples"],
        "rounds": args.rounds,
        "horizon": spec.horizon,
        "laws": list(spec.laws),
        "machine": {
            "cpus": os.cpu_count(),
            "load_avg_at_end": os.getloadavg(),
            "platform": platform.platform(),
            "processor": platform.processor(),
        },
        **results,
        "speedup": serial["evaluate_s"] / cluster["evaluate_s"],
        "speedup_with_worker_setup": serial["evaluate_s"] / (cluster["evaluate_s"] + cluster["worker_setup_s"]),
    }
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
