"""Draw the documentation's figures again (``make figures``): each by its demo's own figure code, in a
short but representative run, copied into ``docs/figures/`` as a PNG of at most 200 kB.

    .venv/bin/python docs/make_figures.py [--only NAME ...] [--work out/figures]

Each run's wall time is printed and kept in ``<work>/times.json`` (the Makefile's comment quotes them).
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FIGURES = ROOT / "docs" / "figures"
MAX_BYTES = 200_000  # each PNG; the whole folder stays under 3 MB

# name in docs/figures: (the commands that draw it, each a list of arguments after the interpreter, or after
# pvbatch for a ParaView script; the PNG they write, relative to the work folder).  Every figure a page shows is
# here, and every one here is shown (tests/test_docs.py checks both).
FEM_POROIB = ["-m", "fem_poroib.cli"]
CONVERGENCE = ["demos/convergence.py", "--models", "neo-hookean", "spring", "linear", "--out", "{work}"]
PLAN = {
    "first_run.png": ([[*FEM_POROIB, "run", "demos/bleb_viscous_per_point.toml", "--t-end", "1", "--output",
                        "{work}/bleb", "--overwrite", "--progress", "0"],
                       [*FEM_POROIB, "plot", "{work}/bleb", "--png", "{work}/first_run.png"]], "first_run.png"),
    "paraview_capsule.png": ([[*FEM_POROIB, "run", "docs/tutorials/capsule_cell.toml", "--output", "{work}/capsule",
                               "--overwrite", "--progress", "0"],
                              ["pvbatch", "docs/tutorials/paraview_view.py", "{work}/capsule", "--png",
                               "{work}/paraview_capsule.png"]], "paraview_capsule.png"),
    "cell_in_python.png": ([["docs/tutorials/cell_in_python.py", "--png", "{work}/cell_in_python.png"]],
                           "cell_in_python.png"),
    "bleb_viscous_per_point.png": ([["demos/bleb.py", "--model", "viscous", "--out", "{work}"]],
                                   "bleb_viscous_per_point.png"),
    "bleb_poroelastic_per_point.png": ([["demos/bleb.py", "--model", "poroelastic", "--out", "{work}"]],
                                       "bleb_poroelastic_per_point.png"),
    "crawl_poroelastic.png": ([["demos/crawl.py", "--model", "poroelastic", "--out", "{work}"]],
                              "crawl_poroelastic.png"),
    "convergence.png": ([CONVERGENCE], "error_vs_h.png"),
    "convergence_in_time.png": ([CONVERGENCE], "error_vs_time.png"),
    "torque.png": ([["demos/torque.py", "--out", "{work}"]], "torque.png"),
    "ball_poroelastic.png": ([["demos/ball_in_flow.py", "--model", "poroelastic", "--N", "16", "--t-end", "0.5",
                               "--out", "{work}"]], "ball_poroelastic.png"),
    "bleb3d.png": ([["demos/bleb3d.py", "--model", m, "--init", i, "--out", "{work}"]
                    for m in ("viscous", "poroelastic") for i in ("ablation", "detachment")]
                   + [["demos/bleb3d.py", "--plot", *(f"{{work}}/bleb3d_{m}_{i}.json" for m in ("viscous", "poroelastic")
                                                      for i in ("ablation", "detachment")), "--out", "{work}"]],
                   "bleb3d.png"),
    "bleb_cut.png": ([["benchmarks/bleb_cut.py", "--report", "benchmarks/reports/scene_accuracy_bleb_4levels.json", "--arc",
                       "benchmarks/reports/scene_accuracy_bleb_arc.json", "--runs", "{work}/bleb_cut", "--png",
                       "{work}/bleb_cut.png"]], "bleb_cut.png"),
    "bleb_scaling.png": ([["benchmarks/bleb_scaling.py", "--json", "{work}/bleb_scaling.json", "--png",
                           "{work}/bleb_scaling.png"]], "bleb_scaling.png"),
    "pareto.png": ([["benchmarks/pareto.py", "--json", "{work}/pareto.json", "--png", "{work}/pareto.png"]],
                   "pareto.png"),
    "scene_accuracy.png": ([["benchmarks/scene_accuracy.py", "--scenes", "bleb", "--json", "{work}/bleb.json"],
                            ["benchmarks/scene_accuracy.py", "--scenes", "crawl", "--json", "{work}/crawl.json"],
                            ["benchmarks/scene_accuracy.py", "--plot", "{work}/bleb.json", "{work}/crawl.json",
                             "--png", "{work}/scene_accuracy.png"]], "scene_accuracy.png"),
}


def command_line(command, work):
    """The argument list of one step: pvbatch (under Xvfb without a display) or this interpreter."""
    args = [c.format(work=work) for c in command]
    if args[0] != "pvbatch":
        return [sys.executable, *args]
    if shutil.which("pvbatch") is None:
        return None
    if os.environ.get("DISPLAY"):
        return args
    return ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24 -noreset", *args]


def shrink(path, limit=MAX_BYTES):
    """Re-encode a PNG above ``limit`` bytes with a 256-colour palette, then smaller until it fits."""
    from PIL import Image

    if path.stat().st_size <= limit:
        return
    image = Image.open(path).convert("RGB")
    scale = 1.0
    while True:
        w, h = image.size
        small = image.resize((max(1, int(w * scale)), max(1, int(h * scale))), Image.LANCZOS) if scale < 1 else image
        small.quantize(colors=256).save(path, optimize=True)
        if path.stat().st_size <= limit or scale < 0.3:
            return
        scale *= 0.85


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=sorted(PLAN), default=None)
    parser.add_argument("--work", default="out/figures", help="folder for the runs' own output")
    args = parser.parse_args(argv)
    work_root = Path(args.work)
    work_root.mkdir(parents=True, exist_ok=True)
    times_path = work_root / "times.json"
    times = json.loads(times_path.read_text()) if times_path.exists() else {}
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = {}  # a command already run for another figure: its folder
    for name in args.only or PLAN:
        commands, produced = PLAN[name]
        key = repr(commands)
        work = done.get(key, work_root / Path(name).stem)
        if key not in done:
            work.mkdir(parents=True, exist_ok=True)
            start = time.monotonic()
            for command in commands:
                cmd = command_line(command, work)
                if cmd is None:
                    print(f"{name}: skipped, no pvbatch (make paraview installs ParaView)", flush=True)
                    break
                print(f"{name}: {' '.join(command).format(work=work)}", flush=True)
                r = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL)
                if r.returncode != 0:
                    print(f"{name}: the run failed (exit {r.returncode})", file=sys.stderr)
                    return 1
            else:
                times[name] = round(time.monotonic() - start, 1)
                print(f"{name}: {times[name]:.0f} s", flush=True)
                done[key] = work
            if key not in done:
                continue
        target = FIGURES / name
        shutil.copyfile(work / produced, target)
        shrink(target)
        print(f"  -> {target.relative_to(ROOT)} ({target.stat().st_size / 1e3:.0f} kB)", flush=True)
    times_path.write_text(json.dumps(times, indent=1) + "\n")
    total = sum(p.stat().st_size for p in FIGURES.glob("*.png"))
    print(f"docs/figures: {total / 1e6:.2f} MB in all; wall times {times}")
    return 0 if total <= 3_000_000 else 1


if __name__ == "__main__":
    sys.exit(main())
