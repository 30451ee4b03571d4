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

# name in docs/figures: (command after the interpreter, the PNG it writes, relative to its work folder)
PLAN = {
    "bleb_viscous_per_point.png": (["demos/bleb.py", "--model", "viscous", "--out", "{work}"],
                                   "bleb_viscous_per_point.png"),
    "bleb_poroelastic_per_point.png": (["demos/bleb.py", "--model", "poroelastic", "--out", "{work}"],
                                       "bleb_poroelastic_per_point.png"),
    "crawl_poroelastic.png": (["demos/crawl.py", "--model", "poroelastic", "--periods", "0.25", "--out", "{work}"],
                              "crawl_poroelastic.png"),
    "convergence.png": (["demos/convergence.py", "--N", "32", "64", "128", "--out", "{work}"], "error_vs_h.png"),
    "convergence_in_time.png": (["demos/convergence.py", "--N", "32", "64", "128", "--out", "{work}"],
                                "error_vs_time.png"),
    "torque.png": (["demos/torque.py", "--N", "32", "--out", "{work}"], "torque.png"),
    "ball_poroelastic.png": (["demos/ball_in_flow.py", "--model", "poroelastic", "--N", "16", "--t-end", "0.5",
                              "--out", "{work}"], "ball_poroelastic.png"),
    "work_precision.png": (["benchmarks/work_precision.py", "--grids", "32", "64", "--repeats", "1",
                            "--json", "{work}/work_precision.json", "--png", "{work}/work_precision.png"],
                           "work_precision.png"),
}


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
        command, produced = PLAN[name]
        key = " ".join(command)
        work = done.get(key, work_root / Path(name).stem)
        if key not in done:
            work.mkdir(parents=True, exist_ok=True)
            cmd = [sys.executable, *(c.format(work=work) for c in command)]
            print(f"{name}: {' '.join(cmd[1:])}", flush=True)
            start = time.monotonic()
            r = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL)
            if r.returncode != 0:
                print(f"{name}: the run failed (exit {r.returncode})", file=sys.stderr)
                return 1
            times[name] = round(time.monotonic() - start, 1)
            print(f"{name}: {times[name]:.0f} s", flush=True)
            done[key] = work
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
