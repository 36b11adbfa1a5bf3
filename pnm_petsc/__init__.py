"""pnm_petsc: viscous injection into soft, disordered porous media, on PETSc.

Importing the package has no side effects: PETSc is initialised by the entry point
(``python -m pnm_petsc``) or by the caller, who imports :mod:`pnm_petsc.solver.simulation` after
``petsc4py.init``.
"""

__version__ = "0.1.0"
