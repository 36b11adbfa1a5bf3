"""The floating-row solid of ``helpers.floating_row_force`` on any number of ranks.

``mpiexec -n N python tests/mpi_floating_row.py OUT.npz``: solves it (the energy line search
takes over from backtracking on |F|) and writes the gathered displacement and how many
solves needed that retry, for ``test_parallel``.
"""

import math
import sys
import types

import numpy as np
import petsc4py

petsc4py.init(sys.argv[:1])
from petsc4py import PETSc  # noqa: E402

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from helpers import floating_row_force, solid  # noqa: E402

from pnm_petsc.solver.lattice import Lattice  # noqa: E402

A, D, H0, E_STAR = 1e-3, 2e-3, 1e-4, 500e3
K0 = 2.0 * E_STAR * math.sqrt(A * H0 / 2.0)
F0 = 4.0 / 3.0 * E_STAR * math.sqrt(A / 2.0) * H0**1.5

lat = Lattice(8, 4, PETSc.COMM_WORLD)
mech = solid(lat, types.SimpleNamespace(a=A, D=D, h0=H0, E_star=E_STAR, k_stab=1e-6 * K0))
mech.force[...] = floating_row_force(lat, F0, 23)
mech.solve()
u = lat.gather(lat.node_da, mech.u)
retries = lat.mpi.allreduce(mech.energy_retries, op=__import__("mpi4py").MPI.MAX)
if lat.mpi.rank == 0:
    np.savez(sys.argv[1], u=u, retries=retries, F0=F0)
mech.destroy()
lat.destroy()
