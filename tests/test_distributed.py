"""The slab-distributed Stokes solver (mpi4py-fft) gives the replicated solver's velocity."""

import shutil
from pathlib import Path

import pytest
from helpers import launch

from fem_poroib.distributed import available

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.skipif(not available(), reason="needs mpi4py-fft (python3-mpi4py-fft)")


@pytest.mark.parametrize("nproc", [1, 2])
def test_distributed_matches_replicated(nproc):
    if nproc > 1 and shutil.which("mpirun") is None:
        pytest.skip("needs mpirun")
    r = launch([ROOT / "tests" / "distributed_check.py"], nproc=nproc, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "worst relative difference" in r.stdout


def test_benchmark_checks_the_exact_solution(tmp_path):
    import json

    path = tmp_path / "d.json"
    r = launch([ROOT / "benchmarks" / "distributed_stokes.py", "--dim", "3", "--N", "16", "--repeats", "1",
                "--json", str(path)], nproc=2, timeout=300)
    assert r.returncode == 0, r.stderr
    row = json.loads(path.read_text())
    assert row["max_error"] < 1e-12 and row["ranks"] == 2 and [tuple(s) for s in row["local_shapes"]] == [(8, 16, 16)] * 2
