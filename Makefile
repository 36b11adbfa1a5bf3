# pnm_petsc: set-up, tests and runs. `make install` once (as root on Debian/Ubuntu), then
# `make test` and `make run`. Override NP (ranks), PY, or MPIEXEC on the command line.

VENV    ?= .venv
PY      := $(VENV)/bin/python
NP      ?= 2
# OpenMPI refuses to run as root without these; --oversubscribe allows NP > cores.
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1
export OMPI_MCA_mpi_yield_when_idle := 1
# One thread per rank: MPI ranks are the parallelism.
export OMP_NUM_THREADS := 1
MPIEXEC ?= mpiexec
# python3-petsc4py is the selector that provides `import petsc4py`: only a Recommends of
# python3-petsc4py-real3.18, so --no-install-recommends would leave it out. The test
# tests/test_install.py checks that every module the code imports comes from this list.
DEBIAN_PACKAGES := python3-petsc4py python3-petsc4py-real libpetsc-real-dev python3-mpi4py \
                   python3-h5py-mpi python3-scipy python3-numpy python3-matplotlib \
                   python3-venv python3-pip openmpi-bin shellcheck
# From PyPI, into the venv: the test tools (vtk's XDMF reader checks the ParaView files).
PIP_TEST_PACKAGES := "pytest>=7" ruff hypothesis "vtk==9.7.2"

.PHONY: install system-packages venv test test-quick test-fresh test-slurm lint run bench bench-scale verify clean help

help:
	@echo "make install   Debian packages (as root), a venv with system site packages, the package"
	@echo "make test      the test suite (pytest, under 10 minutes on 2 cores)"
	@echo "make test-quick  the unit tests only (one piece each, under a minute)"
	@echo "make test-fresh  make install + make test in a new minimal Debian 12 root (root only)"
	@echo "make run       the default case (case A, 80 x 80) on NP=$(NP) ranks"
	@echo "make lint      ruff"
	@echo "make bench     performance benchmark, 64^2 to 1024^2, then run-file I/O (about 50 min; bench/RESULTS.md)"
	@echo "make bench-scale  case A on 1024^2 to percolation on NP ranks, in parts (many hours on 2 cores; runs/scale/README.md)"
	@echo "make verify    verification report (under an hour; runs/verification/REPORT.md)"

install: system-packages venv

system-packages:
	@if command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	  export DEBIAN_FRONTEND=noninteractive; \
	  apt-get update -qq && apt-get install -y -qq --no-install-recommends $(DEBIAN_PACKAGES); \
	elif /usr/bin/python3 -c 'import petsc4py, mpi4py, h5py, scipy' 2>/dev/null; then \
	  echo "not root: using the petsc4py, mpi4py, h5py and scipy already installed"; \
	else \
	  echo "error: run 'make install' as root on Debian/Ubuntu, or see README 'Using an existing PETSc'"; \
	  exit 1; \
	fi

# The venv sees the system's petsc4py/mpi4py/h5py/numpy; --no-deps keeps pip from pulling
# a second numpy or h5py from PyPI (Debian's h5py carries no pip metadata). vtk is for the
# tests only (its XDMF reader checks the ParaView files); it installs no numpy of its own.
venv:
	@test -x $(PY) || /usr/bin/python3 -m venv --system-site-packages $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check --no-deps -e .
	$(PY) -m pip install -q --disable-pip-version-check $(PIP_TEST_PACKAGES)
	$(PY) -c "import petsc4py; petsc4py.init(); from petsc4py import PETSc; import pnm_petsc; \
	  print('pnm_petsc', pnm_petsc.__version__, 'with PETSc', '.'.join(map(str, PETSc.Sys.getVersion())))"

test:
	$(PY) -m pytest -q tests

test-quick:
	$(PY) -m pytest -q -m unit tests

# The README's two commands on a fresh machine: a minimal Debian 12 root (mmdebstrap),
# the committed HEAD cloned into it, `make install` and `make test` run there by chroot.
test-fresh:
	bash .ci/test-fresh

# The batch scripts of runs/cluster/ against a real SLURM: a one-node cluster on this host
# (slurm-wlm and munge, installed if missing), started for tests/test_slurm.py and stopped
# after it, also on failure or Ctrl-C (about 5 minutes; runs/cluster/README.md).
test-slurm:
	bash runs/cluster/localhost/cluster.sh run -- $(PY) -m pytest -q -m slurm tests/test_slurm.py

lint:
	$(VENV)/bin/ruff check pnm_petsc tests

run:
	$(MPIEXEC) -n $(NP) $(PY) -m pnm_petsc $(ARGS)

# Not part of `make test`: long, and their figures depend on an idle machine.
bench:
	$(PY) bench/bench.py $(ARGS)
	$(PY) bench/runfile_bench.py $(RUNFILE_ARGS)

# Issue #15 item 1 for real: hours, so in parts if need be (a checkpointed run continues).
bench-scale:
	MPIEXEC="$(MPIEXEC)" PY="$(PY)" bash runs/scale/run.sh $(NP)

verify:
	$(MPIEXEC) -n $(NP) $(PY) -m pnm_petsc.verify $(ARGS)

clean:
	rm -rf runs/out .pytest_cache
