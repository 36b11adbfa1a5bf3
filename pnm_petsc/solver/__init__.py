"""The distributed solver: lattices on PETSc DMDAs, the two physics, their coupling.

What lives here: :mod:`~pnm_petsc.solver.lattice` (pore and node DMDAs, ghost exchange,
the rank's block), :mod:`~pnm_petsc.solver.assembly` (matrices whose values are rewritten
in place), :mod:`~pnm_petsc.solver.solver_defaults`, :mod:`~pnm_petsc.solver.pressure`
(``PressureProblem``: KSP, prefix ``pressure_``), :mod:`~pnm_petsc.solver.mechanics`
(``MechanicsProblem``: SNES, prefix ``mech_``), :mod:`~pnm_petsc.solver.trapping`
(distributed connected components), :mod:`~pnm_petsc.solver.coupling` (Anderson mixing),
:mod:`~pnm_petsc.solver.simulation` (``Simulation``: the staggered loop, the
event-driven step, the record) and :mod:`~pnm_petsc.solver.fieldio` (each rank's block of
a field to and from HDF5).

May import: :mod:`pnm_petsc.model`, petsc4py, mpi4py, numpy, scipy, h5py. Needs PETSc
initialised by the caller (``petsc4py.init``); importing :mod:`pnm_petsc` does not.
"""
