"""The model without the machinery: configuration, lattice physics, errors.

What lives here: :mod:`~pnm_petsc.model.config` (every key of MODEL.md, defaults,
validation, case files and the shipped presets in ``cases/``),
:mod:`~pnm_petsc.model.physics` (small pure functions of the lattice physics:
conductance, entry pressure, the meniscus flux law, Hertz force and stiffness, radius
from contraction, pore volume, the disorder generator), :mod:`~pnm_petsc.model.errors`
(the errors a run raises and the exit statuses of every command) and the version.

May import: numpy and the standard library only; no PETSc, no MPI, nothing else of
pnm_petsc. This is the bottom layer: every other subpackage may import it.
"""
