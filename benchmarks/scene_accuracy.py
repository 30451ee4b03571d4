"""The scenes' observables against converged references, over resolution and tolerance, against wall time.

For the blebbing cell (`demos/bleb.py --model poroelastic`, Table 1 per point, 20 s) the observables are
the pressure jump's change over the run (%), the bleb's tip height above its neck at the end (µm) and
the time of the front−rear pressure difference's peak (s; the sampled peak refined by the parabola
through it and its two neighbours, so that its error is not the 0.01 s sample spacing). For the
crawling cell (`demos/crawl.py --model poroelastic`, two periods) it is the speed over the two periods.

Each configuration is one run of the demo in a process of its own, one after the other, its
``wall_s`` the demo's stepping loop (samples, mesh and compilation not included).  The configurations:

* **the bleb** at three resolutions (four with ``--levels 4``), each the one before with twice the points
  on the membrane, the cortex and the cytoskeleton's boundary and twice the grid points along each axis
  (the scene's 267 and 64², then 534 and 128², 1068 and 256², 2136 and 512²), and at the
  error-controlled scheme's tolerances; with the fourth level, one run between it and the third (1602
  points on 384², not a level: a check of the extrapolation from the three below);
* **the crawl** at the scene's tolerance, looser and tighter; refined in both grid and mesh, twice (128²
  and the mesh of half the edge, 4.685 µm, with the active tension per link halved, which keeps the
  active stress: a line of the network is crossed by twice as many links; then 256², 2.3425 µm and a
  quarter of it); and refined in one of them only (96² and 128² on the scene's mesh, the finer mesh on
  the 64² grid), to tell which one moves it.

The bleb's cut (its membrane–cortex links in the sector |θ| < 11π/160) is a whole number of points,
0.981 to 1.008 of the sector over these levels, and its observables follow the cut's width
(``benchmarks/bleb_cut.py``); ``--cut-edge arc`` runs the levels with ``links.0.cut_edge = "arc"``, whose
cut is the sector at every level.

A study hours long can be taken in parts: ``--runs DIR`` keeps every run's summary and takes one
already there instead of running it, ``--resume REPORT`` takes the runs a saved report holds.

The **reference** of an observable is its value at the finest resolution (refined in every respect) run at
the tightest tolerance run there.  How converged it is, is told by ``reference_change``: the change of the
observable from the next-coarser such resolution to the reference's (the reference's own error is about a third of it if the
error falls as h², all of it if as h).  Each row's ``error`` is |value − reference| / |reference|; a
need (the cheapest configuration within 1%, within 0.1%) is only stated where ``reference_change``
is below it, else it says that the reference cannot tell.

    .venv/bin/python benchmarks/scene_accuracy.py --json out/scene_accuracy/scene_accuracy.json --png out/scene_accuracy/scene_accuracy.png
    .venv/bin/python benchmarks/scene_accuracy.py --scenes bleb --levels 2
    .venv/bin/python benchmarks/scene_accuracy.py --scenes bleb --levels 4 --resume benchmarks/reports/scene_accuracy_bleb.json --runs out/scene_accuracy/runs --json out/scene_accuracy/bleb.json
    .venv/bin/python benchmarks/scene_accuracy.py --scenes bleb --cut-edge arc --runs out/scene_accuracy/runs --json out/scene_accuracy/bleb_arc.json
    .venv/bin/python benchmarks/scene_accuracy.py --plot out/bleb.json out/crawl.json --png out/scene_accuracy.png
    .venv/bin/python benchmarks/scene_accuracy.py --quick --json out/scene_accuracy/quick.json
"""

import contextlib
import json
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from demo_runs import run_demo  # noqa: E402  (it puts the package on sys.path)
from fem_poroib.cli import ArgumentParser, printer, run_main  # noqa: E402
from fem_poroib.errors import check  # noqa: E402
from fem_poroib.io import save_figure_atomic, save_json_atomic  # noqa: E402

NEEDS = (1e-2, 1e-3)
ACTIVE = "networks.cytoskeleton.active={{ A = {A}, wavelength = 1200.0, period = 100.0 }}"  # the scene's A 1500
HALF_A, QUARTER_A = ACTIVE.format(A=750.0), ACTIVE.format(A=375.0)
BLEB_LEVELS = ((267, 64), (534, 128), (1068, 256), (2136, 512))  # (points on each curve and the network's
# boundary, grid N)
BLEB_RTOLS = {0: (3e-2, 1e-2, 1e-3, 1e-4), 1: (1e-2, 1e-3), 2: (1e-3,), 3: (1e-2,)}  # per level; the scene's is 1e-2
# (the fourth level at the scene's: at the two coarsest levels 1e-2 and 1e-3 differ by at most 1.4e-5 of the
# jump, 5e-5 of the tip and 1e-3 of the peak time, the levels by percent, and 1e-2 saves some of the hours)
BLEB_SCENE = (0, 1e-2)
BLEB_BETWEEN = (((1602, 384), 1e-2),)  # with --levels 4: a run between the 1068- and the 2136-point levels, not
# one of them (a check of the extrapolation from the three below it; benchmarks/bleb_cut.py)
CRAWL_RUNS = (  # (label, sets, rtol); the scene: the mirror mesh of edge 9.37 µm, 64², rtol 4e-4
    ("64², edge 9.37", (), 4e-3), ("64², edge 9.37", (), 1e-3), ("64², edge 9.37", (), 4e-4),
    ("64², edge 9.37", (), 2e-4),  # (at 1e-4 the first steps need dt below the floor of 1e-9 of the 200 s)
    ("96², edge 9.37", ("fluid.N=96",), 4e-4), ("128², edge 9.37", ("fluid.N=128",), 4e-4),
    ("64², edge 4.685, A/2", ("networks.cytoskeleton.h=4.685", HALF_A), 4e-4),
    ("128², edge 4.685, A/2", ("fluid.N=128", "networks.cytoskeleton.h=4.685", HALF_A), 4e-4),
    ("256², edge 2.3425, A/4", ("fluid.N=256", "networks.cytoskeleton.h=2.3425", QUARTER_A), 4e-4),
)
CRAWL_SCENE = ("64², edge 9.37", 4e-4)
# the crawl's refinement in both grid and mesh (the runs refined in one of them are rows beside it)
CRAWL_LEVELS = ("64², edge 9.37", "128², edge 4.685, A/2", "256², edge 2.3425, A/4")


def peak_time(t, y):
    """The time of |y|'s largest sample refined by the parabola through it and its neighbours."""
    t, y = np.asarray(t), np.abs(np.asarray(y))
    k = int(np.argmax(y))
    if k == 0 or k == len(y) - 1:
        return float(t[k])
    a, b, c = y[k - 1], y[k], y[k + 1]
    curvature = a - 2 * b + c
    shift = 0.5 * (a - c) / curvature if curvature < 0 else 0.0
    return float(t[k] + shift * (t[k + 1] - t[k - 1]) / 2)


def bleb_resolution(level):
    """(points, N) of a level of the study (its number), or the (points, N) given."""
    return BLEB_LEVELS[level] if isinstance(level, int) else level


def bleb_label(level):
    """A resolution's label: of a level of the study (its number) or of any (points, N)."""
    points, N = bleb_resolution(level)
    return f"{points} points, {N}²"


def bleb_run(level, rtol, t_end, folder, sample, cut=None, cut_edge="points"):
    """One bleb run of the study at a level (its number) or any (points, N) (``cut``: another half-angle of
    the links' cut sector, benchmarks/bleb_cut.py; ``cut_edge``: the scene's links.cut_edge)."""
    points, N = bleb_resolution(level)
    sets = [f"curves.membrane.points={points}", f"curves.cortex.points={points}",
            f"networks.cytoskeleton.boundary_points={points}", f"fluid.N={N}"]
    sets += [f"links.0.remove_sector={cut!r}"] if cut is not None else []
    sets += ['links.0.cut_edge="arc"'] if cut_edge == "arc" else []
    name = f"bleb_{points}_{N}_{rtol:g}_{t_end:g}s_{sample:g}" + (f"_cut{cut:.6f}" if cut is not None else "") \
        + ("_arc" if cut_edge == "arc" else "")
    s = kept_run("bleb.py", ["--model", "poroelastic", "--t-end", repr(t_end), "--sample", repr(sample), "--rtol",
                             repr(rtol), "--progress", "0", "--out", folder, *[f"--set={x}" for x in sets]],
                 Path(folder) / f"{name}.json")
    label = bleb_label(level)
    if s is None:
        return label, None
    h = s["history"]
    return label, {"wall_s": s["wall_s"], "steps": s["steps"],
                   "values": {"pressure_jump_change_percent": s["pressure_jump_change_percent"],
                              "tip_um": s["tip_um"], "peak_time_s": peak_time(h["t"], h["pressure_drop"])}}


def kept_run(script, args, path):
    """The demo's summary at ``path`` if a run kept it there already (``--runs``), else the demo run."""
    if path.exists():
        try:
            summary = json.loads(path.read_text())
        except ValueError:
            summary = None
        check(isinstance(summary, dict) and {"wall_s", "steps"} <= set(summary), "runs",
              "holds a file that is not a summary the demo wrote: remove it to run that configuration again",
              str(path))
        return summary
    return run_demo(script, args, path)


def read_report(path, name, allowed):
    """A saved report of this study (its rows), or the one-line error of the parameter ``name``."""
    try:
        report = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        report = None
    check(isinstance(report, dict) and isinstance(report.get("rows"), list), name, allowed, path)
    return report


def make_runs_folder(path):
    """The folder of ``--runs``, made if it is not there (a file of that name is refused)."""
    check(not Path(path).exists() or Path(path).is_dir(), "runs", "must be a folder", path)
    Path(path).mkdir(parents=True, exist_ok=True)


def crawl_run(sets, rtol, periods, folder, label):
    name = "".join(c if c.isalnum() or c == "." else "_" for c in label)
    s = kept_run("crawl.py", ["--model", "poroelastic", "--periods", repr(periods), "--rtol", repr(rtol), "--progress",
                              "0", "--out", folder, *[f"--set={x}" for x in sets]],
                 Path(folder) / f"crawl_{name}_{rtol:g}_{periods:g}periods.json")
    if s is None:
        return None
    return {"wall_s": s["wall_s"], "steps": s["steps"], "values": {"speed_um_per_s": s["speed_um_per_s"]}}


def rows_of(scene, runs, levels):
    """The JSON rows of one scene: ``runs`` maps (resolution, rtol) to a run, ``levels`` are the resolutions
    refined in every respect, coarse to fine; the reference is the finest level's tightest tolerance, and
    ``reference_change`` its change from the next-coarser level (at that level's tightest tolerance).
    With three levels whose two changes have one sign and shrink, the observable is also extrapolated
    by Richardson (the observed ratio of the changes, not an assumed order): ``extrapolated``, the
    ``observed_order`` (log₂ of the ratio: each level halves the spacings) and the reference's estimated
    own error; every row then has its ``error_vs_extrapolated`` too."""
    done = [r for r in levels if any(k[0] == r for k in runs)]
    tightest = {r: min(k[1] for k in runs if k[0] == r) for r in done}
    finest = done[-1]
    ref_run = runs[finest, tightest[finest]]
    coarser = runs[done[-2], tightest[done[-2]]] if len(done) > 1 else None
    rows, references = [], {}
    for name, ref in ref_run["values"].items():
        change = abs(coarser["values"][name] - ref) / abs(ref) if coarser else None
        references[name] = {"value": ref, "resolution": finest, "rtol": tightest[finest],
                            "reference_change": change, "extrapolated": None}
        if len(done) >= 3:
            v0, v1, v2 = (runs[r, tightest[r]]["values"][name] for r in done[-3:])
            d1, d2 = v1 - v0, v2 - v1
            if d1 * d2 > 0 and abs(d2) < abs(d1):
                ratio = d1 / d2
                x = v2 + d2 / (ratio - 1)
                references[name].update(extrapolated=x, observed_order=float(np.log2(ratio)),
                                        reference_error=abs(v2 - x) / abs(x))
            else:
                references[name]["not_asymptotic"] = f"the changes between levels, {d1:.4g} then {d2:.4g}, do not " \
                                                      "shrink with one sign: no extrapolation"
        x = references[name]["extrapolated"]
        for (res, rtol), run in runs.items():
            v = run["values"][name]
            rows.append({"scene": scene, "observable": name, "resolution": res, "rtol": rtol, "value": v,
                         "reference": ref, "error": abs(v - ref) / abs(ref), "wall_s": run["wall_s"],
                         "steps": run["steps"], "is_reference": (res, rtol) == (finest, tightest[finest]),
                         "error_vs_extrapolated": None if x is None else abs(v - x) / abs(x)})
    return rows, references


def needs(rows, references, scene_config):
    """Per observable and need: the cheapest configuration within it, or why it cannot be told.  Against
    the extrapolated value where there is one (the reference itself included); else against the reference,
    only where its own change from the next-coarser level is below the need (the reference left out)."""
    out = {}
    for name, ref in references.items():
        mine = [r for r in rows if r["observable"] == name]
        shipped = next(r for r in mine if (r["resolution"], r["rtol"]) == scene_config)
        extrapolated = ref["extrapolated"] is not None
        out[name] = {"scene": {"error": shipped["error"], "wall_s": shipped["wall_s"],
                               "error_vs_extrapolated": shipped["error_vs_extrapolated"]},
                     "against": "extrapolated" if extrapolated else "reference"}
        for need in NEEDS:
            if extrapolated:
                ok = sorted((r for r in mine if r["error_vs_extrapolated"] <= need), key=lambda r: r["wall_s"])
                out[name][f"{need:g}"] = {"cheapest": ok[0] if ok else None, "why": None if ok else
                                          "no configuration run is within it of the extrapolated value"}
                continue
            if ref["reference_change"] is None or ref["reference_change"] >= need:
                change = ref["reference_change"] if ref["reference_change"] is not None else float("nan")
                out[name][f"{need:g}"] = {"cheapest": None, "why": f"the reference itself changed {change:.2%} "
                                          "from the next-coarser resolution: it cannot tell errors this small"}
                continue
            ok = sorted((r for r in mine if r["error"] <= need and not r["is_reference"]), key=lambda r: r["wall_s"])
            out[name][f"{need:g}"] = {"cheapest": ok[0] if ok else None,
                                      "why": None if ok else "no configuration but the reference reaches it"}
    return out


def analyse(scene, runs, quick=False):
    """(rows, references, needs) of one scene's runs."""
    if scene == "bleb":
        levels = [f"{p} points, {N}²" for p, N in BLEB_LEVELS]
        rows, refs = rows_of(scene, runs, levels)
        return rows, refs, needs(rows, refs, (levels[BLEB_SCENE[0]], BLEB_SCENE[1]))
    rows, refs = rows_of(scene, runs, CRAWL_LEVELS)
    return rows, refs, needs(rows, refs, CRAWL_SCENE)


def runs_of(report, scene):
    """The runs of one scene back from a saved report's rows."""
    runs = {}
    for r in report["rows"]:
        if r["scene"] == scene:
            run = runs.setdefault((r["resolution"], r["rtol"]), {"values": {}, "wall_s": r["wall_s"],
                                                                  "steps": r["steps"]})
            run["values"][r["observable"]] = r["value"]
    return runs


def plot(rows, references, path):
    import matplotlib  # only where a figure is asked for

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [(s, o) for s in ("bleb", "crawl") for o in references.get(s, {})]
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.8), squeeze=False)
    for ax, (scene, name) in zip(axes[0], names):
        ref = references[scene][name]
        key = "error" if ref["extrapolated"] is None else "error_vs_extrapolated"  # the reference is a point too then
        mine = [r for r in rows if r["scene"] == scene and r["observable"] == name
                and (key == "error_vs_extrapolated" or not r["is_reference"])]
        # a resolution's marker and colour the same in every panel, its reference's (not drawn) among them
        resolutions = list(dict.fromkeys(r["resolution"] for r in rows if r["scene"] == scene))
        for i, res in enumerate(resolutions):
            sel = sorted((r for r in mine if r["resolution"] == res), key=lambda r: r["wall_s"])
            if not sel:
                continue
            ax.loglog([r["wall_s"] for r in sel], [max(r[key], 1e-7) for r in sel], "os^Dv"[i % 5] + "-",
                      color=f"C{i % 10}", label=res)
            for r in sel:
                ax.annotate(f"{r['rtol']:g}", (r["wall_s"], max(r[key], 1e-7)), fontsize=6,
                            textcoords="offset points", xytext=(3, 3))
        for need in NEEDS:
            ax.axhline(need, color="gray", ls=":", lw=1)
        change = ref["reference_change"]
        if key == "error" and change is not None:
            ax.axhline(change, color="k", ls="--", lw=1, label="reference's own change")
        ax.set(xlabel="wall s (one core)", ylabel="relative error" + (" (against the extrapolation)" if key !=
                                                                    "error" else " (against the reference)"),
               title=f"{scene}: {name}")
        ax.legend(fontsize=6)
    fig.tight_layout()
    save_figure_atomic(fig, path)


def main(argv=None):
    parser = ArgumentParser(prog="scene_accuracy.py", description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", choices=("bleb", "crawl"), default=["bleb", "crawl"])
    parser.add_argument("--levels", type=int, choices=(2, 3, 4), default=3, help="the bleb's resolutions (default 3; "
                        "the fourth, 2136 points and 512², takes hours, and adds a run between it and the third, "
                        "1602 points on 384²)")
    parser.add_argument("--jobs", type=int, choices=(1, 2), default=1, help="runs side by side (2: their wall "
                        "times then share the machine)")
    parser.add_argument("--cut-edge", choices=("points", "arc"), default="points", help="the bleb's links.cut_edge "
                        "(arc: its cut is the sector at every level, not a whole number of points; "
                        "benchmarks/bleb_cut.py)")
    parser.add_argument("--json", default=None)
    parser.add_argument("--png", default=None)
    parser.add_argument("--quick", action="store_true", help="the bleb to 0.1 s at its scene's resolution, two "
                        "tolerances (the interface, not the study)")
    parser.add_argument("--resume", default=None, metavar="JSON", help="take the runs this report holds instead of "
                        "running them again (a longer study goes on from a shorter one)")
    parser.add_argument("--runs", default=None, metavar="DIR", help="keep each run's demo summary in this folder, "
                        "and take a summary already there instead of running it again")
    parser.add_argument("--plot", nargs="+", default=None, metavar="JSON",
                        help="analyse these reports' runs again (e.g. the bleb's and the crawl's) instead of running; "
                        "with --png and --json, draw and save them together")
    args = parser.parse_args(argv)
    say = printer()
    rows, references, answers = [], {}, {}
    if args.plot:  # the saved reports' runs, analysed again (and drawn, and saved with --json)
        for path in args.plot:
            report = json.loads(Path(path).read_text())
            for scene in report["references"]:
                r, references[scene], answers[scene] = analyse(scene, runs_of(report, scene))
                rows += r
    resumed = read_report(args.resume, "resume", "must be a report this script wrote (--json)") if args.resume \
        else {"rows": []}
    resumed_edge = resumed.get("cut_edge", "points")
    check(not args.resume or resumed_edge == args.cut_edge, "resume",
          f"holds runs of links.cut_edge = {resumed_edge!r}, not of --cut-edge {args.cut_edge}", args.resume)
    if args.runs:
        make_runs_folder(args.runs)
    with (contextlib.nullcontext(args.runs) if args.runs else tempfile.TemporaryDirectory(prefix="fem_poroib_scenes_")
          ) as folder:
        if "bleb" in args.scenes and not args.plot:
            t_end, sample = (0.1, 0.01) if args.quick else (20.0, 0.01)
            plan = {0: (1e-2, 1e-3)} if args.quick else {k: v for k, v in BLEB_RTOLS.items() if k < args.levels}
            runs = runs_of(resumed, "bleb")
            configs = [(level, rtol) for level, rtols in plan.items() for rtol in rtols]
            configs += list(BLEB_BETWEEN) if args.levels == 4 and not args.quick else []
            configs = [(level, rtol) for level, rtol in configs if (bleb_label(level), rtol) not in runs]
            with ThreadPoolExecutor(args.jobs) as pool:
                done = pool.map(lambda c: (c[1], *bleb_run(c[0], c[1], t_end, folder, sample, cut_edge=args.cut_edge)),
                                configs)
                for rtol, label, run in done:
                    check(run is not None, "bleb", "a run stopped unstable", (label, rtol))
                    runs[label, rtol] = run
                    say(f"bleb {label}, rtol {rtol:g}: " + ", ".join(f"{k} {v:.6g}" for k, v in run["values"].items())
                        + f"; {run['steps']} steps, {run['wall_s']:.1f} s")
            r, references["bleb"], answers["bleb"] = analyse("bleb", runs)
            rows += r
        if "crawl" in args.scenes and not args.quick and not args.plot:
            runs = runs_of(resumed, "crawl")
            for label, sets, rtol in CRAWL_RUNS:
                if (label, rtol) in runs:
                    continue
                run = crawl_run(sets, rtol, 2.0, folder, label)
                check(run is not None, "crawl", "a run stopped unstable", (label, rtol))
                runs[label, rtol] = run
                say(f"crawl {label}, rtol {rtol:g}: speed {run['values']['speed_um_per_s']:.6g} µm/s; "
                    f"{run['steps']} steps, {run['wall_s']:.1f} s")
            r, references["crawl"], answers["crawl"] = analyse("crawl", runs)
            rows += r
    for scene, per in answers.items():
        for name, ans in per.items():
            ref = references[scene][name]
            say(f"{scene} {name}: reference {ref['value']:.6g} ({ref['resolution']}, rtol {ref['rtol']:g}; "
                + (f"{ref['reference_change']:.2%} from the next-coarser resolution" if ref["reference_change"]
                   is not None else "one resolution only") + f"); the scene's error {ans['scene']['error']:.2%} in "
                f"{ans['scene']['wall_s']:.1f} s")
            if ref["extrapolated"] is not None:
                say(f"  extrapolated {ref['extrapolated']:.6g} (observed order {ref['observed_order']:.2f}; the "
                    f"reference {ref['reference_error']:.2%} from it, the scene "
                    f"{ans['scene']['error_vs_extrapolated']:.2%})")
            elif ref.get("not_asymptotic"):
                say(f"  {ref['not_asymptotic']}")
            key = "error_vs_extrapolated" if ref["extrapolated"] is not None else "error"
            for need in NEEDS:
                a = ans[f"{need:g}"]
                c = a["cheapest"]
                say(f"  within {need:.1%}: " + (f"{c['resolution']}, rtol {c['rtol']:g}: {c[key]:.2%} in "
                                                  f"{c['wall_s']:.1f} s" if c else a["why"]))
    if args.json:
        save_json_atomic(args.json, {"cut_edge": args.cut_edge, "rows": rows, "references": references,
                                     "needs": answers})
        say(f"wrote {args.json}")
    if args.png:
        plot(rows, references, args.png)
        say(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    run_main(main)
