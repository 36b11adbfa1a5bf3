"""The distributed solver: lattices on PETSc DMDAs, the two physics, their coupling, the
step and the run driver.

What lives here, bottom up:

- the lattice: :mod:`~.lattice` (pore and node DMDAs, ghost exchange, the rank's block),
  :mod:`~.assembly` (matrices whose values are rewritten in place), :mod:`~.fieldio` (each
  rank's block of a field to and from HDF5), :mod:`~.gather` (whole fields on rank 0, for
  output only);
- the pressure: :mod:`~.pressure_problem` (the equations), :mod:`~.meniscus_set` (which
  menisci flow), :mod:`~.pressure_solver` (KSP, prefix ``pressure_``, rate control),
  :mod:`~.trapping` (distributed connected components);
- the solid: :mod:`~.solid_problem` (the equations), :mod:`~.solid_solver` (SNES, prefix
  ``mech_``), :mod:`~.diagnosis` (why a solve failed, in words);
- PETSc options: :mod:`~.options` (one scope, defaults the user overrides, the
  preconditioner choice by size and the lag budget of both physics);
- the step: :mod:`~.state` (the invasion state), :mod:`~.radii`, :mod:`~.coupler` (the
  staggered loop), :mod:`~.anderson`, :mod:`~.coupled_newton` (prefix ``couple_``),
  :mod:`~.relaxation`, :mod:`~.steprule` (how time advances), :mod:`~.record` (series,
  summary), :mod:`~.messages` (the failure messages), :mod:`~.simulation` (the pieces
  wired, one step);
- the run: :mod:`~.driver` (the loop and its observers), :mod:`~.checkpoint` (what a
  checkpoint holds, restart).

May import: :mod:`pnm_petsc.model`, petsc4py, mpi4py, numpy, scipy, h5py. Needs PETSc
initialised by the caller (``petsc4py.init``); importing :mod:`pnm_petsc` does not.
"""
