"""Run a demo script in its own process and read its JSON summary (shared by the studies here).

Importing it also puts the repository on ``sys.path``, so that the scripts here find ``fem_poroib``
without an installed package.
"""

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fem_poroib.io import save_json_atomic  # noqa: E402


def run_demo(script, args, json_path):
    """``python demos/SCRIPT ARGS --json JSON_PATH``: its summary, or None if it stopped unstable (exit 3)."""
    cmd = [sys.executable, str(ROOT / "demos" / script), *map(str, args), "--json", str(json_path)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    if r.returncode == 3:
        return None
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[1:])} failed:\n{r.stderr}")
    return json.loads(Path(json_path).read_text())


def halving(dts, jobs, run, compare):
    """The Δt study's rows: for each Δt, ``run(Δt)`` and ``run(Δt/2)`` (side by side with ``jobs=2``;
    a run returns its summary, None if unstable) and, when both ran, what ``compare(a, b)`` says.
    Each row is printed as a JSON line as soon as it is made."""
    rows = []
    for dt in dts:
        with ThreadPoolExecutor(jobs) as pool:
            a, b = pool.map(run, (dt, dt / 2))
        row = {"dt": dt, "stable": a is not None, "stable_half": b is not None}
        if a is not None and b is not None:
            row.update(compare(a, b))
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def save_rows(path, rows, **study):
    """A study's rows and what it varied (``study``: model, final time or periods) as JSON, if ``path`` is given."""
    if path:
        save_json_atomic(path, {**study, "rows": rows})
