"""Case 4: how the cost of the symbolic pipeline grows with the number of joints n.

Per robot and repetition, from scratch: load the robot, derive the dynamics, build the full and
the simplified law, emit each law's ``step`` (double and float), build the shared library with
``rled.codegen.host_build.build`` into a FRESH cache directory (cold compile), then build it again (warm:
a cache hit, hashing only). The generated C is measured in lines and in object bytes (``size``
of the unit compiled alone with the strict flags and -O2). The end-to-end pipeline time
load + derive + law + emit + cold compile (double) is the figure for the "panda under 60 s"
target. Growth is summarised by least-squares exponents p of y ~ n^p over n = 2, 6, 7 (three
points, and the two-link arm is planar with a hand-chosen parameter set, so read p loosely),
and against n*m (m = number of base parameters), which is what the laws' size follows.
"""

from __future__ import annotations

import time

from .common import Context, fmt, fmt_range, loglog_slope, object_size, summary, table

LAWS = ("full", "simplified")
REALS = ("double", "float")


def run(ctx: Context, done: dict) -> dict:
    from rled import controllers, robot_models
    from rled.codegen.emitter import emit
    from rled.codegen.host_build import build
    from rled.studies.scenario.model import default_gains

    st = ctx.settings
    root = st.work_dir / "growth"
    out: dict = {"reps": st.build_reps, "robots": {}}
    for robot_name in st.robots:
        samples: dict[str, list[float]] = {}

        def add(key: str, value: float) -> None:
            samples.setdefault(key, []).append(value)  # noqa: B023 - used within this iteration only

        sizes: dict = {}
        for rep in range(st.build_reps):
            t0 = time.perf_counter()
            robot = robot_models.load_robot(robot_name)
            t1 = time.perf_counter()
            dyn = robot_models.derive(robot)
            t2 = time.perf_counter()
            add("load_s", t1 - t0)
            add("derive_s", t2 - t1)
            gains = default_gains(robot)
            for law_name in LAWS:
                t3 = time.perf_counter()
                law = controllers.build_law(law_name, dyn, gains)
                t4 = time.perf_counter()
                add(f"{law_name}.build_s", t4 - t3)
                for real in REALS:
                    short = {"two_link_benchmark": "twolink"}.get(robot_name, robot_name)
                    where = root / f"rep{rep}" / robot_name / law_name / real
                    t5 = time.perf_counter()
                    unit = emit({"step": law.step}, where / "src", prefix=f"{short}_{law_name}", real=real)
                    t6 = time.perf_counter()
                    cold = build(unit, cache_dir=where / "cache")
                    t7 = time.perf_counter()
                    warm = build(unit, cache_dir=where / "cache")
                    t8 = time.perf_counter()
                    if cold.cached or not warm.cached:
                        raise RuntimeError(
                            f"cache state unexpected for {unit.name}: cold {cold.cached}, warm {warm.cached}"
                        )
                    add(f"{law_name}.{real}.emit_s", t6 - t5)
                    add(f"{law_name}.{real}.compile_cold_s", t7 - t6)
                    add(f"{law_name}.{real}.compile_warm_s", t8 - t7)
                    if real == "double":
                        add(f"{law_name}.pipeline_s", (t2 - t0) + (t4 - t3) + (t6 - t5) + (t7 - t6))
                    if rep == 0:
                        ref_unit = ctx.unit(robot_name, law_name, real, {"step": ctx.law(robot_name, law_name).step})
                        obj, _ = ctx.object(ref_unit)
                        text = unit.source.read_text()
                        sizes[f"{law_name}.{real}"] = {
                            "c_lines": text.count("\n"),
                            "c_bytes": len(text.encode()),
                            "identical_to_context_unit": text == ref_unit.source.read_text(),
                            "object": object_size(obj),
                            "library_bytes": cold.library.stat().st_size,
                        }
                        sizes[f"{law_name}.instructions"] = law.step.n_instructions()
            sizes["n"], sizes["m"] = dyn.n, dyn.regressor.m
        rec = {
            "n": sizes.pop("n"),
            "m": sizes.pop("m"),
            "sizes": sizes,
            "times": {k: summary(v) for k, v in samples.items()},
        }
        out["robots"][robot_name] = rec

    robots = list(out["robots"].values())
    ns = [r["n"] for r in robots]
    nm = [r["n"] * r["m"] for r in robots]
    fits = {}
    series = {
        "derive_s": [r["times"]["derive_s"]["median"] for r in robots],
        "full.build_s": [r["times"]["full.build_s"]["median"] for r in robots],
        "full.instructions": [r["sizes"]["full.instructions"] for r in robots],
        "simplified.instructions": [r["sizes"]["simplified.instructions"] for r in robots],
        "full.c_lines": [r["sizes"]["full.double"]["c_lines"] for r in robots],
        "full.object_text": [
            r["sizes"]["full.double"]["object"].get("text", r["sizes"]["full.double"]["object"]["file_bytes"])
            for r in robots
        ],
        "full.compile_cold_s": [r["times"]["full.double.compile_cold_s"]["median"] for r in robots],
        "full.pipeline_s": [r["times"]["full.pipeline_s"]["median"] for r in robots],
    }
    for key, ys in series.items():
        fits[key] = {"exponent_vs_n": loglog_slope(ns, ys), "exponent_vs_nm": loglog_slope(nm, ys)}
    out["fits"] = fits
    return out


def report(res: dict) -> str:
    rows = []
    for robot, r in res["robots"].items():
        t = r["times"]
        rows.append(
            [
                robot,
                r["n"],
                r["m"],
                fmt_range(t["load_s"], 1e3),
                fmt_range(t["derive_s"], 1e3),
                fmt_range(t["full.build_s"], 1e3),
                fmt_range(t["simplified.build_s"], 1e3),
                fmt_range(t["full.pipeline_s"]),
                fmt_range(t["simplified.pipeline_s"]),
            ]
        )
    t1 = table(
        [
            "robot",
            "n",
            "m",
            "load ms",
            "derive ms",
            "full law build ms",
            "simplified law build ms",
            "full: load→derive→law→emit→cold compile s",
            "simplified: same s",
        ],
        rows,
    )
    rows = []
    for robot, r in res["robots"].items():
        t, s = r["times"], r["sizes"]
        for law in LAWS:
            for real in REALS:
                z = s[f"{law}.{real}"]
                obj = z["object"]
                rows.append(
                    [
                        robot,
                        law,
                        real,
                        f"{s[f'{law}.instructions']:,}",
                        f"{z['c_lines']:,}",
                        f"{obj.get('text', 0):,}",
                        f"{obj['file_bytes']:,}",
                        fmt_range(t[f"{law}.{real}.emit_s"], 1e3),
                        fmt_range(t[f"{law}.{real}.compile_cold_s"]),
                        fmt_range(t[f"{law}.{real}.compile_warm_s"], 1e3),
                    ]
                )
    t2 = table(
        [
            "robot",
            "law",
            "real",
            "instructions",
            "C lines",
            ".o text bytes",
            ".o file bytes",
            "emit ms",
            "compile cold s",
            "build warm (cache hit) ms",
        ],
        rows,
    )
    rows = [[k, fmt(v["exponent_vs_n"], 2), fmt(v["exponent_vs_nm"], 2)] for k, v in res["fits"].items()]
    t3 = table(["quantity", "exponent p, y ~ n^p", "exponent, y ~ (n·m)^p"], rows)
    head = f"{res['reps']} repetition(s) from scratch per robot, median (min–max); cold compiles in fresh cache directories."
    return "\n\n".join([head, t1, t2, "Growth (least-squares over the three robots):", t3])
