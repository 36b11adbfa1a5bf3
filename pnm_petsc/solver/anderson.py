"""Anderson acceleration of the staggered coupling loop (opt-in: ``couple_anderson``).

The loop of MODEL.md section 7 is a fixed-point iteration ``u -> G(u)`` on the node
displacements: radii from ``u``, pressure on those radii, then the solid's equilibrium
``G(u)`` under that pressure. It contracts fast on case A (rate about 1e-3) but slowly on a
solid ten times softer (E* = 50 kPa: rates 0.7 - 0.95, so 20 - 100 iterations a step).
Anderson mixing (Walker and Ni 2011, "type II") picks the next displacement as the
combination of the last ``depth`` mechanics outputs that minimises the linearised residual
``G(u) - u``. The fixed point, and the stopping test on ``max |dr| / rbar``, are those of
the plain loop: only the iterates that lead there differ.
"""

import numpy as np
from mpi4py import MPI

__all__ = ["Anderson"]


class Anderson:
    """Anderson mixing of a distributed fixed-point iteration ``x -> g(x)``.

    Each rank passes its own block of ``x`` and ``g`` (flat arrays); the small least-squares
    problem is formed from global dot products, so every rank takes the same step.

    Parameters
    ----------
    depth : int
        Number of past residual differences kept (>= 1).
    comm : mpi4py.MPI.Comm
        Communicator of the distributed vectors.
    """

    def __init__(self, depth, comm):
        if depth < 1:
            raise ValueError(f"Anderson depth must be >= 1, got {depth}")
        self.depth, self.comm = int(depth), comm
        self.reset()

    def reset(self):
        """Forget the history (the map changed, or a mixed iterate was rejected)."""
        self._dF, self._dG = [], []
        self._f = self._g = None

    def _global(self, local):
        out = np.empty_like(local)
        self.comm.Allreduce(local, out, op=MPI.SUM)
        return out

    def step(self, x, g):
        """The next iterate from the current one ``x`` and its image ``g = G(x)``.

        Parameters
        ----------
        x, g : ndarray
            This rank's block of the iterate and of its image (same shape).

        Returns
        -------
        ndarray
            The mixed iterate (``g`` itself while there is no history).
        """
        f = (g - x).ravel()
        gf = g.ravel()
        if self._f is not None:
            self._dF.append(f - self._f)
            self._dG.append(gf - self._g)
            if len(self._dF) > self.depth:
                del self._dF[0], self._dG[0]
        self._f, self._g = f, gf.copy()
        if not self._dF:
            return g.copy()
        dF = np.stack(self._dF)
        A = self._global(dF @ dF.T)
        b = self._global(dF @ f)
        # Tikhonov-regularised normal equations: near-collinear differences (a converging
        # iteration) must not blow the coefficients up.
        A[np.diag_indices_from(A)] += 1e-10 * max(float(np.trace(A)), np.finfo(float).tiny)
        gamma = np.linalg.solve(A, b)
        return (gf - gamma @ np.stack(self._dG)).reshape(g.shape)
