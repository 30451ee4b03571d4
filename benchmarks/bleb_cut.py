"""The bleb's observables against the width of its cut, and its resolution study corrected for it.

The blebbing cell starts by cutting the membrane–cortex links of the points with |θ| < 11π/160
(``links.remove_sector``).  The cut holds a whole number of points, so its arc is that many point
spacings: not the sector's 2 · 11π/160, but up to a spacing more or less, by an amount that goes up
and down with the point count (of the sector's arc, 267 points cut 0.981, 534 points 1.008, 1068
points 0.994, 1602 points 1.008, 2136 points 1.001).  The observables follow the cut's width, so
this O(h) term, of changing sign, is mixed into the resolution study's changes
(``benchmarks/scene_accuracy.py``).

This study measures the observables' **sensitivity to the cut**: at one resolution (``--level``: the
study's levels, by default the second, 534 points on 128²) it runs the bleb with the sector as it is,
narrowed by one point on each side and widened by one (the half-angle set halfway between two
points' angles), and takes the slope of each observable against the cut's arc over the sector's
(the two one-sided slopes are given too: their difference says how linear it is).  With ``--arc``, the runs
of ``scene_accuracy.py --cut-edge arc`` (links.cut_edge = "arc": the links at the sector's edges keep the
share of their stiffness outside it) are measured against the corrected extrapolation (an observable the
levels do not extrapolate, against the finest corrected run).  Each run of the
resolution study (a report of ``scene_accuracy.py``, and the summaries kept in ``--runs`` of runs
between its levels) is then **corrected to the sector's arc**, value − slope · (ratio − 1), and the
corrected levels are extrapolated as the study does (Richardson from the observed ratio of the
changes, where they shrink with one sign).  A run between the levels is a check: its corrected
value against what the extrapolation predicts at its resolution (the error taken to fall as the
observed order of the point spacing).

    .venv/bin/python benchmarks/bleb_cut.py --report benchmarks/reports/scene_accuracy_bleb.json --runs out/scene_accuracy/runs --json out/bleb_cut/bleb_cut.json
    .venv/bin/python benchmarks/bleb_cut.py --report out/scene_accuracy/bleb.json --runs out/scene_accuracy/runs --arc out/scene_accuracy/bleb_arc.json --json out/bleb_cut/bleb_cut.json
    .venv/bin/python benchmarks/bleb_cut.py --quick --json out/bleb_cut/quick.json
"""

import json
import math
import re
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scene_accuracy as study  # noqa: E402  (it puts the package on sys.path)
from fem_poroib.cli import ArgumentParser, printer, run_main  # noqa: E402
from fem_poroib.errors import check  # noqa: E402
from fem_poroib.io import save_json_atomic  # noqa: E402
from fem_poroib.structures import Curve  # noqa: E402

SECTOR = 11 * math.pi / 160  # the scenes' links.remove_sector
SCENE_RTOL = 1e-2  # the scenes' tolerance (demos/bleb_poroelastic*.toml)
CORTEX = ((15.0, 15.0), 9.99)  # the link's curve a, about whose centre the sector is taken
KEPT = re.compile(r"bleb_(\d+)_(\d+)_([0-9.e-]+)_20s_0\.01\.json$")  # scene_accuracy's kept 20 s runs


def angles(points):
    """|θ| of each point of a curve of ``points`` points, about the centre the scene's links take the sector
    around (scene._link_pairs)."""
    (cx, cy), radius = CORTEX
    X = Curve.circle((cx, cy), radius, points).s
    return np.abs(np.arctan2(X[:, 1] - cy, X[:, 0] - cx))


def cut_ratio(points, half_angle=SECTOR):
    """(points cut, the cut's arc over the sector's) for a circle of ``points`` points."""
    n = int((angles(points) < half_angle).sum())
    return n, n * (2 * math.pi / points) / (2 * SECTOR)


def sectors(points):
    """The half-angles that cut one point fewer on each side, the sector's own, and one more on each side."""
    a = np.unique(np.round(angles(points), 12))  # a pair of points (or the one at θ = 0) each
    inside = a[a < SECTOR]
    outside = a[a >= SECTOR]
    check(len(inside) >= 2, "level", "needs at least two distinct angles inside the sector", points)
    return (float(0.5 * (inside[-2] + inside[-1])), SECTOR, float(0.5 * (outside[0] + outside[1])))  # (numpy 2's repr)


def sensitivity(level, rtol, t_end, folder, jobs):
    """Each observable's slope against the cut's ratio at one level: three runs, the sector narrowed, as it
    is and widened."""
    points, _ = study.BLEB_LEVELS[level]
    with ThreadPoolExecutor(jobs) as pool:
        runs = list(pool.map(lambda s: study.bleb_run(level, rtol, t_end, folder, 0.01,
                                                     cut=None if s == SECTOR else s), sectors(points)))
    rows = []
    for s, (_, run) in zip(sectors(points), runs):
        check(run is not None, "level", "a run of the cut's sensitivity stopped unstable", (points, s))
        n, ratio = cut_ratio(points, s)
        rows.append({"half_angle": s, "cut_points": n, "ratio": ratio, "values": run["values"],
                     "wall_s": run["wall_s"], "steps": run["steps"]})
    (lo, mid, hi) = rows
    slopes = {}
    for name in mid["values"]:
        v = [r["values"][name] for r in rows]
        r = [row["ratio"] for row in rows]
        left, right = (v[1] - v[0]) / (r[1] - r[0]), (v[2] - v[1]) / (r[2] - r[1])
        slope = (v[2] - v[0]) / (r[2] - r[0])
        slopes[name] = {"slope": slope, "left": left, "right": right,
                        "relative_slope": slope / mid["values"][name],  # d ln(value) / d ratio
                        "nonlinearity": abs(right - left) / abs(slope) if slope else None}
    return {"level": study.bleb_label(level), "rtol": rtol, "t_end": t_end, "runs": rows, "slopes": slopes}


def resolution_runs(report, runs_folder):
    """{(label, points, N, rtol, on a level): {"values", "wall_s", "steps"}}: the report's runs, and the
    kept 20 s summaries in ``runs_folder`` (runs between the levels among them) that it does not hold."""
    out = {}
    for (label, rtol), run in study.runs_of(report, "bleb").items():
        m = re.fullmatch(r"(\d+) points, (\d+)²", label)
        check(m is not None, "report", "holds a bleb resolution not of the form 'P points, N²'", label)
        out[label, int(m[1]), int(m[2]), rtol] = run
    levels = set(study.BLEB_LEVELS)
    for path in sorted(Path(runs_folder).glob("bleb_*_20s_0.01.json")) if runs_folder else ():
        m = KEPT.search(path.name)
        if m is None:
            continue
        points, N, rtol = int(m[1]), int(m[2]), float(m[3])
        label = study.bleb_label(study.BLEB_LEVELS.index((points, N))) if (points, N) in levels else \
            f"{points} points, {N}²"
        if any(k[0] == label and k[3] == rtol for k in out):
            continue
        try:
            summary = json.loads(path.read_text())
        except ValueError:
            summary = None
        check(isinstance(summary, dict) and {"wall_s", "steps", "history"} <= set(summary), "runs",
              "holds a file that is not a summary the bleb demo wrote", str(path))
        h = summary["history"]
        out[label, points, N, rtol] = {"wall_s": summary["wall_s"], "steps": summary["steps"], "values": {
            "pressure_jump_change_percent": summary["pressure_jump_change_percent"], "tip_um": summary["tip_um"],
            "peak_time_s": study.peak_time(h["t"], h["pressure_drop"])}}
    return out


def corrected(runs, slopes, levels=len(study.BLEB_LEVELS)):
    """Each run with its cut's ratio and its values corrected to the sector's arc; the corrected levels
    extrapolated (scene_accuracy.rows_of), and each run between the levels against the prediction."""
    level_labels = [study.bleb_label(k) for k in range(levels)]  # the rest: runs to check the prediction by
    rows, fixed = [], {}
    for (label, points, N, rtol), run in sorted(runs.items(), key=lambda kv: (kv[0][1], -kv[0][3])):
        n, ratio = cut_ratio(points)
        values = {k: v - slopes[k]["slope"] * (ratio - 1) for k, v in run["values"].items()}
        rows.append({"resolution": label, "points": points, "N": N, "rtol": rtol, "cut_points": n, "ratio": ratio,
                     "on_level": label in level_labels, "values": run["values"], "corrected": values,
                     "wall_s": run["wall_s"], "steps": run["steps"]})
        if label in level_labels:
            fixed[label, rtol] = {"values": values, "wall_s": run["wall_s"], "steps": run["steps"]}
    raw = {(r["resolution"], r["rtol"]): {"values": r["values"], "wall_s": r["wall_s"], "steps": r["steps"]}
           for r in rows if r["on_level"]}
    _, raw_refs = study.rows_of("bleb", raw, level_labels)
    _, refs = study.rows_of("bleb", fixed, level_labels)
    for r in rows:
        r["error_vs_extrapolated"] = {}
        for name, ref in refs.items():
            x, _ = measured_against(ref)
            finest = next(f for f in rows if (f["resolution"], f["rtol"]) == (ref["resolution"], ref["rtol"]))
            r["error_vs_extrapolated"][name] = {"raw": abs(r["values"][name] - x) / abs(x),
                                                "corrected": abs(r["corrected"][name] - x) / abs(x)}
            # the error at the finest level, carried to this spacing at the observed order
            if not r["on_level"] and ref["extrapolated"] is not None:
                e = finest["corrected"][name] - x
                predicted = x + e * (finest["points"] / r["points"]) ** ref["observed_order"]
                r.setdefault("predicted", {})[name] = predicted
    for name, ref in refs.items():  # what the next level should give, corrected and as it will be run
        finest = [p for p, _ in study.BLEB_LEVELS].index(next(r["points"] for r in rows if r["on_level"] and
                                                              r["resolution"] == ref["resolution"]))
        if ref["extrapolated"] is None or finest + 1 == len(study.BLEB_LEVELS) or any(
                r["points"] == study.BLEB_LEVELS[finest + 1][0] for r in rows):  # run: a row of its own
            continue
        points, N = study.BLEB_LEVELS[finest + 1]
        x = ref["extrapolated"]
        value = x + (ref["value"] - x) * (study.BLEB_LEVELS[finest][0] / points) ** ref["observed_order"]
        ref["next_level"] = {"resolution": study.bleb_label(finest + 1), "corrected": value,
                             "value": value + slopes[name]["slope"] * (cut_ratio(points)[1] - 1)}
    return rows, refs, raw_refs


def measured_against(ref):
    """What an observable's errors are measured against, (value, its name): its corrected extrapolation, or
    where the corrected levels do not extrapolate it, its finest corrected run."""
    if ref["extrapolated"] is not None:
        return ref["extrapolated"], "the corrected extrapolation"
    return ref["value"], f"the corrected run at {ref['resolution']}"


def tightest(rows):
    """The run of each resolution at its tightest tolerance."""
    out = {}
    for r in rows:
        if r["resolution"] not in out or r["rtol"] < out[r["resolution"]]["rtol"]:
            out[r["resolution"]] = r
    return out


def plot(rows, refs, arc_rows, path):
    """Each observable's error against the corrected extrapolation over the point count: the runs as cut
    (by points), corrected to the sector's cut, and cut by arc; the runs beside the levels hollow."""
    import matplotlib  # only where a figure is asked for

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n, ref in refs.items() if ref["extrapolated"] is not None]
    fig, axes = plt.subplots(1, max(len(names), 1), figsize=(4.4 * max(len(names), 1), 3.8), squeeze=False)
    mine = sorted(tightest(rows).values(), key=lambda r: r["points"])
    for ax, name in zip(axes[0], names):
        ref = refs[name]
        x = ref["extrapolated"]
        for key, marker, label in (("raw", "o", "cut by points"), ("corrected", "s", "corrected to the sector")):
            for on, fill in ((True, None), (False, "none")):
                sel = [r for r in mine if r["on_level"] == on]
                if sel:
                    ax.loglog([r["points"] for r in sel], [max(r["error_vs_extrapolated"][name][key], 1e-6)
                                                           for r in sel],
                              marker + ("-" if on else ""), mfc=fill, color="C0" if key == "raw" else "C1",
                              label=label + ("" if on else " (beside the levels)"))
        arc = tightest([r for r in arc_rows if r["observable"] == name])
        if arc:
            pts = sorted((int(k.split()[0]), r["error_vs_corrected_extrapolation"]) for k, r in arc.items())
            ax.loglog(*zip(*pts), "^-", color="C2", label="cut by arc")
        finest = max(r["points"] for r in mine if r["on_level"])
        p = np.array([min(r["points"] for r in mine), finest])
        ax.loglog(p, ref["reference_error"] * (finest / p) ** ref["observed_order"], ":", color="gray", lw=1,
                  label=f"order {ref['observed_order']:.2f}")
        for need in (1e-2, 1e-3):
            ax.axhline(need, color="gray", ls="--", lw=0.8)
        ticks = sorted({r["points"] for r in mine})
        ax.set_xticks(ticks, [str(t) for t in ticks], fontsize=7)
        ax.minorticks_off()
        ax.set(xlabel="points on each curve (the grid refined with them)",
               ylabel="relative error against the corrected extrapolation", title=f"{name}: {x:.4g}")
        ax.legend(fontsize=6)
        ax.yaxis.label.set_size(8)
    fig.tight_layout()
    study.save_figure_atomic(fig, path)


def main(argv=None):
    parser = ArgumentParser(prog="bleb_cut.py", description=__doc__.splitlines()[0])
    parser.add_argument("--level", type=int, choices=(0, 1, 2), default=1,
                        help="the resolution study's level at which the cut's sensitivity is measured (0: the "
                        "scene's 267 points on 64²; default 1: 534 points on 128²)")
    parser.add_argument("--report", default=str(Path(__file__).resolve().parent / "reports" / "scene_accuracy_bleb.json"),
                        help="the resolution study's report (scene_accuracy.py --json) to correct")
    parser.add_argument("--runs", default=None, metavar="DIR", help="the resolution study's kept summaries (its "
                        "--runs: runs between its levels among them), where this study keeps its own runs too")
    parser.add_argument("--arc", default=None, metavar="JSON", help="a report of scene_accuracy.py --cut-edge arc: "
                        "its runs' errors against the corrected extrapolation")
    parser.add_argument("--levels", type=int, choices=(3, 4), default=4, help="extrapolate from the report's first "
                        "LEVELS levels (the three finest of them); the finer runs are checks of the prediction")
    parser.add_argument("--jobs", type=int, choices=(1, 2), default=1)
    parser.add_argument("--json", default=None)
    parser.add_argument("--png", default=None)
    parser.add_argument("--quick", action="store_true", help="the sensitivity at the scene's resolution over 0.1 s "
                        "(the interface, not the study)")
    args = parser.parse_args(argv)
    say = printer()
    report = study.read_report(args.report, "report", "must be a report of scene_accuracy.py (--json)")
    check(report.get("cut_edge", "points") == "points", "report", "must be of the points' cut (not --cut-edge arc)",
          args.report)
    arc = study.read_report(args.arc, "arc", "must be a report of scene_accuracy.py --cut-edge arc") if args.arc \
        else None
    check(arc is None or arc.get("cut_edge") == "arc", "arc", "must be a report of scene_accuracy.py --cut-edge arc",
          args.arc)
    if args.runs:
        study.make_runs_folder(args.runs)
    level, t_end = (0, 0.1) if args.quick else (args.level, 20.0)
    with tempfile.TemporaryDirectory(prefix="fem_poroib_cut_") as scratch:
        sens = sensitivity(level, 1e-2, t_end, args.runs or scratch, args.jobs)
        for r in sens["runs"]:
            say(f"{sens['level']}, half-angle {r['half_angle']:.6f}: {r['cut_points']} points cut, ratio "
                f"{r['ratio']:.4f}: " + ", ".join(f"{k} {v:.6g}" for k, v in r["values"].items()))
        for name, s in sens["slopes"].items():
            say(f"  {name}: slope {s['slope']:.4g} per unit ratio ({s['relative_slope']:.3g} of itself; one-sided "
                f"{s['left']:.4g}, {s['right']:.4g})")
        rows, refs, raw_refs = corrected(resolution_runs(report, args.runs), sens["slopes"], args.levels)
    for r in rows:
        say(f"{r['resolution']}, rtol {r['rtol']:g}: {r['cut_points']} cut, ratio {r['ratio']:.4f}; corrected "
            + ", ".join(f"{k} {r['values'][k]:.6g} -> {v:.6g}" for k, v in r["corrected"].items())
            + ("" if r["on_level"] else "; predicted " + ", ".join(
                f"{v:.6g} ({abs(r['corrected'][k] - v) / abs(v):.2%} off)" for k, v in r.get("predicted", {}).items())))
    scene = None if args.quick else next((r for r in rows if r["points"] == study.BLEB_LEVELS[0][0]
                                          and r["rtol"] == SCENE_RTOL and r["on_level"]), None)
    for name, ref in refs.items():
        raw = raw_refs[name]
        say(f"{name}: corrected, " + (f"extrapolated {ref['extrapolated']:.6g} (observed order "
                                      f"{ref['observed_order']:.2f}; the finest {ref['reference_error']:.2%} from it)"
                                      if ref["extrapolated"] is not None else ref.get("not_asymptotic", "one level"))
            + "; uncorrected, " + (f"extrapolated {raw['extrapolated']:.6g} (order {raw['observed_order']:.2f})"
                                   if raw["extrapolated"] is not None else raw.get("not_asymptotic", "one level")))
        if "next_level" in ref:
            n = ref["next_level"]
            say(f"  predicted at {n['resolution']}: {n['value']:.6g} ({n['corrected']:.6g} corrected)")
        if scene is not None:
            say(f"  the scene ({scene['resolution']}, rtol {scene['rtol']:g}) as run: "
                f"{scene['error_vs_extrapolated'][name]['raw']:.2%} from {measured_against(ref)[1]}")
    arc_rows = []
    for r in arc["rows"] if arc else ():
        ref = refs.get(r["observable"])
        if r["scene"] != "bleb" or ref is None:
            continue
        x, against = measured_against(ref)
        arc_rows.append({k: r[k] for k in ("observable", "resolution", "rtol", "value", "wall_s", "steps")}
                        | {"against": against, "error_vs_corrected_extrapolation": abs(r["value"] - x) / abs(x)})
    for name in dict.fromkeys(r["observable"] for r in arc_rows):
        for r in tightest(q for q in arc_rows if q["observable"] == name).values():
            say(f"arc cut, {r['resolution']}, rtol {r['rtol']:g}: {name} {r['value']:.6g}, "
                f"{r['error_vs_corrected_extrapolation']:.2%} from {r['against']}")
    if args.json:
        save_json_atomic(args.json, {"sector": SECTOR, "quick": args.quick, "report": args.report, "levels": args.levels,
                                     "sensitivity": sens, "rows": rows, "references": refs,
                                     "uncorrected_references": raw_refs, "arc": arc_rows})
        say(f"wrote {args.json}")
    if args.png:
        plot(rows, refs, arc_rows, args.png)
        say(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    run_main(main)
