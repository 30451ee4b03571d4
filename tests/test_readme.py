"""The README's API example runs as written (shortened only by its own final time)."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_readme_api_example_runs(tmp_path):
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    example = next(b for b in blocks if "Simulation(" in b)
    script = tmp_path / "example.py"
    script.write_text(example + "\nassert sim.t > 0.099 and abs(net.q_owned).max() < 3e-5\nprint('ok', sim.step_count)\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().startswith("ok")
