"""Faults of the time step: a given explicit dt above the stability limit, a state growing as an
unstable mode does, the documented recovery (restart from the last good state with a smaller dt),
what a restart takes from the command line, and runs too long to finish.

Every process runs under a timeout (tests/helpers.py's ``launch``), so a hang fails the test.
"""

import math

import numpy as np
import pytest
from helpers import ROOT, TINY, launch, launch_each

from fem_poroib.errors import InstabilityError, ParameterError
from fem_poroib.radial import setup as radial_setup  # (not "setup": pytest would call it)
from fem_poroib.reference import RadialProblem
from fem_poroib.stepping.guard import GROWTH, GROWTH_RATE, Guard

RADIAL = ROOT / "demos" / "radial_relaxation.py"
# The N = 32 disk's explicit limit: 1.45e-3 with Debian 12's gmsh (docs/performance.md), 1.50e-3 with Debian 13's,
# whose mesh of the same disk differs; the tests read the limit from the messages and compare it to this.
LIMIT_32 = 1.45e-3
FEM_POROIB = ["-m", "fem_poroib.cli"]
SHEAR = ROOT / "docs" / "tutorials" / "capsule_cell.toml"  # a cell in a background shear flow


def limit_in(text, before):
    """The number that follows ``before`` in ``text``."""
    return float(text.split(before, 1)[1].split(",")[0].split(" ")[0])


def one_line(r):
    """The run's one error line (asserting there is one, and no traceback)."""
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    lines = [s for s in r.stderr.splitlines() if "error:" in s]
    assert len(lines) == 1, r.stderr[-3000:]
    return lines[0]


# --- a given dt above the limit --------------------------------------------------------------
@pytest.mark.parametrize("nproc", [1, 2])
def test_a_given_dt_above_the_limit_is_refused_before_the_run(tmp_path, nproc):
    save = tmp_path / "x.npz"
    r = launch([RADIAL, "--N", "32", "--dt", "0.01", "--t-end", "0.04", "--save", save,
                "--checkpoint", tmp_path / "c.npz"], nproc=nproc, timeout=300)
    assert r.returncode == 2, r.stderr
    line = one_line(r)
    assert "explicit-euler's stability limit" in line and "(got 0.01)" in line, line
    assert limit_in(line, "dt: must be at most ") == pytest.approx(LIMIT_32, rel=0.05), line
    assert "L2/qmax" not in r.stdout and not save.exists()  # refused before the first step, nothing saved


def test_a_background_shear_at_twelve_times_its_limit_is_refused(tmp_path):
    """The capsule cell in shear flow at 12 times its estimated explicit limit (3.76e-4 s): refused
    naming the limit, instead of a run that ends with the cell moved far off."""
    r = launch([*FEM_POROIB, "run", SHEAR, "--dt", "0.0045", "--t-end", "0.009", "--set", "time.rtol=none",
                "--checkpoint", tmp_path / "c.npz"], timeout=300)
    assert r.returncode == 2, r.stderr
    line = one_line(r)
    assert "dt: must be at most" in line and "explicit-euler's stability limit" in line, line
    limit = float(line.split("must be at most ")[1].split(",")[0])
    assert 0.0045 / limit > 10, line
    assert not (tmp_path / "c.npz").exists()


# --- the growth check ------------------------------------------------------------------------
def test_an_unstable_run_allowed_to_start_stops_on_its_growth_before_anything_is_saved(tmp_path):
    """--allow-unstable-dt runs dt = 0.01 (7 times the limit): the guard stops it (exit 3) while the
    displacement is still far below a grid spacing (what the speed limit alone would wait for), and
    the last good state goes beside the checkpoint; no result is saved."""
    save, checkpoint = tmp_path / "x.npz", tmp_path / "run" / "c.npz"
    r = launch([RADIAL, "--N", "32", "--dt", "0.01", "--t-end", "0.04", "--save", save, "--checkpoint", checkpoint,
                "--allow-unstable-dt"], timeout=300)
    assert r.returncode == 3, r.stderr
    line = one_line(r)
    assert "the structures' RMS speed grew" in line and "unstable at step 4" in line, line
    assert limit_in(line, "estimated largest stable dt ") == pytest.approx(LIMIT_32, rel=0.15), line
    assert " at the last good state" in line, line
    assert not save.exists()
    good = np.load(tmp_path / "run" / "c.last_good.npz")
    assert int(good["steps"]) == 3 and np.abs(good["q"]).max() < 1 / 32  # below a grid spacing
    assert f"last good state (step 3, t = 0.03): {tmp_path / 'run' / 'c.last_good.npz'}" in line


def test_the_documented_recovery_restarts_from_the_last_good_state_with_a_smaller_dt(tmp_path):
    """docs/reliability.md: a run stopped by its instability restarts from its last good state with a
    smaller dt, which replaces the checkpoint's (one line says so), and ends well; without --dt the
    automatic dt replaces the checkpoint's given one."""
    checkpoint = tmp_path / "c.npz"
    r = launch([RADIAL, "--N", "32", "--dt", "0.01", "--t-end", "1", "--checkpoint", checkpoint,
                "--allow-unstable-dt"], timeout=300)
    assert r.returncode == 3, r.stderr
    good = tmp_path / "c.last_good.npz"
    r = launch([RADIAL, "--N", "32", "--t-end", "0.1", "--restart", good, "--dt", "0.0005", "--checkpoint",
                tmp_path / "d.npz"], timeout=300)
    assert r.returncode == 0, r.stderr
    assert "restart: dt 0.0005 (given) replaces the checkpoint's 0.01" in r.stdout + r.stderr
    assert "dt = 0.0005 (given; estimated stable dt" in r.stdout and "140 steps" in r.stdout, r.stdout
    final = r.stdout.splitlines()[-1]
    assert "end t = 0.1" in final and float(final.split("L2 = ")[1].split(",")[0]) < 0.02, final
    r = launch([RADIAL, "--N", "32", "--t-end", "0.1", "--restart", good, "--checkpoint", tmp_path / "e.npz"],
               timeout=300)
    assert r.returncode == 0, r.stderr
    said = r.stdout + r.stderr
    assert "restart: dt 0.0005 (auto: below 0.5 of the stable " in said and " estimated at the restored state) " \
           "replaces the checkpoint's given 0.01" in said, said
    assert limit_in(said, "below 0.5 of the stable ") == pytest.approx(LIMIT_32, rel=0.15), said


def test_a_restart_at_the_checkpoints_unstable_dt_is_refused_at_the_restored_state(tmp_path):
    checkpoint = tmp_path / "c.npz"
    r = launch([RADIAL, "--N", "32", "--dt", "0.01", "--t-end", "1", "--checkpoint", checkpoint,
                "--allow-unstable-dt"], timeout=300)
    assert r.returncode == 3, r.stderr
    r = launch([RADIAL, "--N", "32", "--t-end", "0.1", "--restart", tmp_path / "c.last_good.npz", "--dt", "0.01",
                "--checkpoint", tmp_path / "d.npz"], timeout=300)
    assert r.returncode == 2, r.stderr
    line = one_line(r)  # refused at the initial state, before the restart is read
    assert limit_in(line, "dt: must be at most ") == pytest.approx(LIMIT_32, rel=0.05), line


def _guard(every=1):
    sim, _ = radial_setup(N=32, dt=5e-4)
    return Guard(sim.system, every)


@pytest.mark.parametrize("every", [1, 10])
def test_the_growth_criterion_on_speed_histories(every):
    """The criterion alone, on the speeds a check would measure (a move per check of ``every`` steps):
    an unstable mode's geometric growth fires once it is GROWTH times its start; a force switched on
    mid-interval (two jumps, then steady), a slow physical growth, and a run at rest do not."""
    guard = _guard(every)
    h = guard.speed_limit

    def fires(moves):
        guard._reset_growth()
        for k, m in enumerate(moves):
            guard.kept_step, guard.kept_t = k * every, k * every * 1.0
            problem = guard._check_growth(m, every, float(every))
            if problem is not None:
                return k, problem
        return None

    unstable = [1e-6 * h * (2.0 ** every) ** k for k in range(12)]
    fired = fires(unstable)
    assert fired is not None and "RMS speed grew" in fired[1]
    k = fired[0]
    if every == 1:  # the first check at which the speed is GROWTH times the streak's start
        assert unstable[k] / unstable[0] >= GROWTH > unstable[k - 1] / unstable[0]
    else:  # 2^10 per check: GROWTH at once, but only the third growing check fires
        assert k == 3
    switched_on = [1e-6 * h] * 3 + [1e-3 * h, 1e-1 * h] + [1e-1 * h] * 6
    assert fires(switched_on) is None
    slow = [1e-6 * h * (1.1 ** every) ** k for k in range(60)]  # faster than 1.1 per step is rarely physical...
    assert fires(slow) is None  # ...but below GROWTH_RATE: the speed limit's check remains for it
    assert GROWTH_RATE > 1.1
    assert fires([0.0] * 5 + [1e-12 * h, 1e-11 * h, 1e-10 * h, 1e-9 * h]) is None  # rest


def test_the_growth_check_stops_an_unstable_run_in_process():
    sim, _ = radial_setup(N=32, dt=0.01, allow_unstable_dt=True)
    with pytest.raises(InstabilityError, match="RMS speed grew"):
        sim.advance_to(0.04)
    assert sim.step_count == 3 and math.isclose(sim.t, 0.03)


def test_a_stable_run_never_trips_the_growth_check():
    """Forward Euler at 0.99 of its limit: the slowest decaying mode is the stiff one, |1 − Δt λ| ≈ 0.98 per
    step; nothing grows, the run ends."""
    sim, _ = radial_setup(N=32, dt=0.99 * 1.4475e-3)
    sim.advance_to(0.1)
    assert sim.t == pytest.approx(0.1)


# --- runs too long to finish ---------------------------------------------------------------------
def test_a_run_of_too_many_steps_is_refused(tmp_path):
    bad = [(["--dt", "5e-4", "--t-end", "1e300"], "dt"),  # "dt: 0.0005 makes 2e+303 steps from t = 0 to 1e+300"
           (["--t-end", "1e300"], "dt"),  # auto: "dt: auto gives 0.0005 ..., 2e+303 steps to t = 1e+300"
           (["--dt", "1e-300", "--t-end", "0.1"], "dt")]
    cases = [["--N", "32", *args, "--checkpoint", tmp_path / "c.npz"] for args, _ in bad]
    for (args, name), r in zip(bad, launch_each(RADIAL, cases)):
        assert r.returncode == 2, (args, r.stderr)
        assert one_line(r).split("error: ")[1].startswith(f"{name}:"), (args, r.stderr)


@pytest.mark.parametrize("options, cause", [
    (dict(problem=RadialProblem(mu_E=1e12)), "the structures' forces against their drag (material = neo-hookean, mu_E = 1e+12"),
    (dict(mu=1e-12), "the fluid's response to the forces (32^2 grid, L = 1.0, mu = 1e-12"),
])
def test_an_automatic_dt_of_a_stiff_case_is_refused_naming_the_cause(options, cause):
    with pytest.raises(ParameterError) as info:
        radial_setup(N=32, t_end=0.1, **options)
    text = str(info.value)
    assert text.startswith("dt: auto gives") and "more than 1e+09" in text and cause in text, text


def test_advance_to_a_time_of_too_many_steps_is_refused():
    sim, _ = radial_setup(N=32, dt=5e-4)
    with pytest.raises(ParameterError, match="^t: "):
        sim.advance_to(1e300)
    assert sim.step_count == 0


@pytest.mark.parametrize("nproc", [1, 2])
def test_fem_poroib_run_restart_takes_the_given_dt(tmp_path, nproc):
    """`fem-poroib run --restart` with --dt or --set time.dt: the given step replaces the checkpoint's."""
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY.replace("t_end = 0.001", "t_end = 0.002"))
    first = launch([*FEM_POROIB, "run", scene, "--checkpoint", tmp_path / "c.npz"], nproc=nproc, timeout=300)
    assert first.returncode == 0, first.stderr
    for option in (["--dt", "0.00025"], ["--set", "time.dt=0.00025"]):
        r = launch([*FEM_POROIB, "run", scene, "--restart", tmp_path / "c.npz", "--t-end", "0.004", *option,
                    "--checkpoint", tmp_path / "d.npz"], nproc=nproc, timeout=300)
        assert r.returncode == 0, r.stderr
        assert "restart: dt 0.00025 (given) replaces the checkpoint's 0.0005" in r.stdout, r.stdout
        assert "dt = 0.00025, 8 steps to t = 0.004" in r.stdout, r.stdout
        assert int(np.load(tmp_path / "d.npz")["steps"]) == 4 + 8


def test_fem_poroib_run_restart_takes_the_given_tolerance(tmp_path):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY.replace("t_end = 0.001", "t_end = 0.002"))
    r = launch([*FEM_POROIB, "run", scene, "--rtol", "1e-3", "--checkpoint", tmp_path / "c.npz"], timeout=300)
    assert r.returncode == 0, r.stderr
    r = launch([*FEM_POROIB, "run", scene, "--restart", tmp_path / "c.npz", "--t-end", "0.004", "--rtol", "1e-4",
                "--dt", "1e-5", "--checkpoint", tmp_path / "d.npz"], timeout=300)
    assert r.returncode == 0, r.stderr
    assert "restart: rtol 0.0001 (this run's) replaces the checkpoint's 0.001" in r.stdout, r.stdout
    assert "restart: the first dt tried 1e-05 (given) replaces the checkpoint's proposal" in r.stdout, r.stdout
