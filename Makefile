# Set-up and the project's main jobs.  Every target installs what it needs the first time
# (Debian packages, the venv, an editable install) and skips that afterwards.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
APT_PACKAGES := python3-dolfinx python3-gmsh python3-meshio python3-scipy python3-numba \
                python3-matplotlib python3-h5py python3-pytest python3-venv python3-setuptools python3-pip openmpi-bin \
                $(DOCS_APT_PACKAGES)
# `make docs`: Sphinx with MyST Markdown (Debian's; a set-up made before they were listed gets them from `make docs`).
DOCS_APT_PACKAGES := python3-sphinx python3-myst-parser
# FFTW plans make the Stokes solve ~2.5x faster than scipy.fft at N = 64; Debian 13 does not
# ship python3-pyfftw, and fem_poroib then uses scipy.fft.
# python3-mpi4py-fft: the slab-distributed Stokes solver (fem_poroib.distributed); its tests skip without it.
OPTIONAL_APT_PACKAGES := python3-pyfftw python3-mpi4py-fft
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
# The compiled forms and loops are cached where every run looks for them, `$FEM_POROIB_CACHE` or else
# ~/.cache/fem_poroib (`fem-poroib info` names it): the targets below use the same cache as a user's runs.
NP ?= 2
MPIRUN := mpirun -n $(NP)

# ParaView and Xvfb (`make paraview`, optional): pvpython/pvbatch for docs/tutorials/paraview_view.py, which opens
# a run's files with ParaView's readers and renders a picture; Debian's ParaView draws through X, so without a
# display it runs on Xvfb's virtual screen (xvfb-run).  tests/test_paraview_script.py skips without pvbatch.
PARAVIEW_APT_PACKAGES := paraview xvfb
# ffmpeg (`make movies`, optional): `fem-poroib plot --movie FILE.mp4` (H.264); without it the movie is a GIF.
MOVIE_APT_PACKAGES := ffmpeg

# The Debian packages of $(1) that are not installed, installed (with sudo unless root).
define apt_install
	@SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	missing=$$(for p in $(1); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:" $$missing; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
endef

.PHONY: setup radial test benchmark docs figures paraview movies clean
setup: $(VENV)/.installed $(VENV)/.warm

$(VENV)/.apt:
	@SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	missing=$$(for p in $(APT_PACKAGES) $(OPTIONAL_APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  $$SUDO apt-get update -qq; \
	  for p in $(OPTIONAL_APT_PACKAGES); do \
	    apt-cache policy $$p 2>/dev/null | grep -q 'Candidate: [0-9]' || missing=$$(echo $$missing | tr ' ' '\n' | grep -vx $$p); \
	  done; \
	  echo "installing Debian packages:" $$missing; \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
	/usr/bin/python3 -m venv --system-site-packages $(VENV)
	touch $@

$(VENV)/.installed: $(VENV)/.apt pyproject.toml
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	$(PY) -c "import fem_poroib, dolfinx; print('fem_poroib ready on dolfinx', dolfinx.__version__)"
	touch $@

# Compile ahead what the shipped scenes, demos and tutorials need (70 s once on two cores; 4 s when the cache
# holds it), again whenever the package or a shipped scene changes: their first runs then wait for no compiler.
WARMED := $(shell find fem_poroib -name '*.py') $(wildcard demos/*.toml docs/tutorials/*.toml) \
          docs/tutorials/own_material.py
$(VENV)/.warm: $(VENV)/.installed $(WARMED)
	$(VENV)/bin/fem-poroib warm --shipped
	touch $@

# The main job: the paper's radial validation under MPI, printing its error table.
radial: setup
	$(MPIRUN) $(PY) demos/radial_relaxation.py --N 128 --t-end 0.1

test: setup
	$(PY) -m pytest -q tests

benchmark: setup
	$(PY) benchmarks/step_cost.py

# The documentation as HTML in docs/_build/html: the Markdown pages, the README as the introduction, the
# demos as pages made from their own source (docs/_ext/demo_pages.py); any warning fails the build.
docs: setup
	$(call apt_install,$(DOCS_APT_PACKAGES))
	$(PY) -m sphinx -E -W --keep-going -q -b html docs docs/_build/html
	@echo "docs built: docs/_build/html/index.html"

# The documentation's figures, drawn again into docs/figures/ by the demos' own figure code, with
# short but representative runs (the list and flags: docs/make_figures.py; their own output in
# out/figures/); each PNG at most 200 kB.  About 10 minutes on 2 cores for the scenes' figures, measured
# with `make figures` (wall seconds; the convergence and poroelastic bleb runs re-measured later), and
# the two studies of speed against error on top (measured as the benchmarks themselves, one core each):
#   bleb_viscous_per_point.png      demos/bleb.py --model viscous (20 s, forward Euler)          163
#   bleb_poroelastic_per_point.png  demos/bleb.py --model poroelastic (its error-controlled rkc2)  216
#   crawl_poroelastic.png           demos/crawl.py --model poroelastic --periods 0.25             22
#   convergence.png, convergence_in_time.png  demos/convergence.py --N 32 64 128                 26
#   torque.png                      demos/torque.py --N 32                                         10
#   ball_poroelastic.png            demos/ball_in_flow.py --model poroelastic --N 16 --t-end 0.5    8
#   pareto.png                      benchmarks/pareto.py (every integrator, 2-D and 3-D)         2090
#   scene_accuracy.png              benchmarks/scene_accuracy.py, the bleb then the crawl        4340
#   bleb_cut.png                    benchmarks/bleb_cut.py (the cut's sensitivity, 3 runs)        134
FIGURES := docs/figures
FIGURES_RUN := out/figures
figures: setup
	mkdir -p $(FIGURES) $(FIGURES_RUN)
	$(PY) docs/make_figures.py --work $(FIGURES_RUN)

# Debian 12, measured on a busy 2-core machine: `apt-get install paraview xvfb` 69 s (161 packages, 171 MB to
# fetch, 921 MB on disk), then `apt-get install ffmpeg` 18 s.
paraview:
	$(call apt_install,$(PARAVIEW_APT_PACKAGES))
	@pvbatch --version

movies:
	$(call apt_install,$(MOVIE_APT_PACKAGES))
	@ffmpeg -hide_banner -version | head -1

clean:
	rm -rf $(VENV) .cache docs/_build docs/demos "$${FEM_POROIB_CACHE:-$$HOME/.cache/fem_poroib}"
