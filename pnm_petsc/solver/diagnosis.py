"""Why the solid or the coupling loop did not converge: the sentences of the error messages.

:class:`SolidDiagnosis` reads the springs of a :class:`~.solid_problem.SolidProblem` at
the displacements it is given; every method is collective and returns the same text on
every rank.
"""

import numpy as np
from mpi4py import MPI

from .lattice import grid_view


class SolidDiagnosis:
    """Where a solve of the solid (or the loop around it) went wrong, in words.

    Parameters
    ----------
    problem : SolidProblem
        The solid whose springs it reads.
    """

    #: A node whose springs give it less than this fraction of K(h0) along an axis has no
    #: solid support there (both contacts open or about to; with Mindlin contacts also no
    #: tangential stiffness left, open or sliding): only the pore pressure places it.
    WEAK = 1e-2

    def __init__(self, problem):
        self.problem = problem
        self.lat, self.cfg = problem.lat, problem.cfg
        self.K0, self.F0 = problem.K0, problem.F0
        self.fixed, self.mindlin = problem.fixed, problem.mindlin

    def _axis_stiffness(self, X):
        """Contractions and the stiffness of every owned node along x and y (collective).

        Returns ``(H, S)``: the four springs' contractions (see :meth:`_springs_at`) and
        ``(2, nnx, nny)`` stiffnesses (normal springs of the axis, plus with Mindlin
        contacts the tangential ones across it).
        """
        H, _, K = self.problem.springs_at(X)
        S = np.stack([K[0] + K[1], K[2] + K[3]])
        if self.mindlin:
            kt = self.problem.shear[1]
            S += np.stack([kt[2] + kt[3], kt[0] + kt[1]])
        return H.copy(), S

    def _describe(self, idx, H, S, what):
        """``x/y of node (i, j)`` with the contacts of that axis (this rank's node)."""
        d, k, l = idx
        i, j = int(self.lat.NI[k, l]), int(self.lat.NJ[k, l])
        hi, lo = H[2 * d, k, l] / self.cfg.h0, H[2 * d + 1, k, l] / self.cfg.h0
        side = ("east", "west") if d == 0 else ("north", "south")
        return (f"{what} {'xy'[d]} of node ({i}, {j}): its {side[0]} and {side[1]} contacts at "
                f"h = {hi:.3g} and {lo:.3g} h0, stiffness along {'xy'[d]} "
                f"{S[d, k, l] / self.K0:.2g} K(h0)")

    def _first(self, text):
        """The text of the rank that has one (collective)."""
        return next((t for t in self.lat.mpi.allgather(text) if t), "")

    def _global_argmax(self, values):
        """``(value, index)`` of the global maximum over the free dofs; the index on the
        lowest rank that holds it, None elsewhere (collective)."""
        v = np.where(self.fixed[None], -np.inf, values)
        idx = np.unravel_index(int(np.argmax(v)), v.shape) if v.size else None
        mine = float(v[idx]) if idx is not None else -np.inf
        best = self.lat.mpi.allreduce(mine, op=MPI.MAX)
        rank = self.lat.mpi.allreduce(self.lat.mpi.rank if mine == best else self.lat.mpi.size,
                                      op=MPI.MIN)
        return best, (idx if self.lat.mpi.rank == rank else None)

    def worst_residual(self, X, F, unheld):
        """Where the residual ``F`` at displacement ``X`` is largest, in words (collective).

        ``unheld`` ends the sentence when no contact holds that node on that axis.
        """
        R = np.abs(grid_view(F.getArray(readonly=True), 2, self.lat.nnx, self.lat.nny))
        val, idx = self._global_argmax(R)
        H, S = self._axis_stiffness(X)
        text = ""
        if idx is not None:
            text = self._describe(idx, H, S, f"largest residual {val / self.F0:.3g} F(h0) on")
            if S[idx] < self.WEAK * self.K0:
                text += (": no contact holds it on that axis, so the pore pressure alone "
                         f"pushes it across the open gap and {unheld}")
        return self._first(text)

    def next_to_open(self, X, X_before, dlam):
        """The closed contact that opens first if the path from ``X_before`` to ``X`` (a
        step ``dlam`` of a continuation) goes on: the smallest ``h / (-dh/dlam)`` over
        closed, unloading contacts (collective).

        Returns
        -------
        text : str
            Its node and the contacts of that axis (empty if no closed contact unloads).
        ahead : float
            How much further along the path it opens (``inf`` if none).
        """
        H, S = self._axis_stiffness(X)
        H_before, _ = self._axis_stiffness(X_before)
        rate = (H - H_before) / dlam
        with np.errstate(invalid="ignore", divide="ignore"):
            ahead = np.where((H > 0.0) & (rate < 0.0), H / -rate, np.inf)
        # per node and axis, the sooner of its two contacts on that axis
        per_axis = np.stack([np.minimum(ahead[0], ahead[1]), np.minimum(ahead[2], ahead[3])])
        val, idx = self._global_argmax(-per_axis)
        text = ""
        if idx is not None and np.isfinite(val):
            text = self._describe(idx, H, S, f"the contact that opens first along the path "
                                  f"({-val:.2g} further) is on")
        return self._first(text), -val

    #: A coupling loop that still changes the radii by this much (relative to rbar) after
    #: couple_max_it iterations is not converging slowly: it oscillates.
    OSCILLATING = 0.1

    def cycle_diagnosis(self, u, u_prev, change=0.0):
        """Why the coupling loop did not converge, if it cannot.

        Parameters
        ----------
        u : PETSc.Vec
            The displacement after the last solve.
        u_prev : ndarray
            This rank's block of the displacement before the last solve.
        change : float
            The last radius change (``max |dr| / rbar``).

        Returns
        -------
        str or None
            A sentence naming the node that moved most in the last iteration when it went
            from one contact of an axis to the other or has no solid support there
            (:attr:`WEAK`), or when the loop oscillates (``change`` above
            :attr:`OSCILLATING`); None when it only converges slowly (collective: the same
            on every rank).
        """
        U = grid_view(u.getArray(readonly=True), 2, self.lat.nnx, self.lat.nny)
        P = grid_view(u_prev, 2, self.lat.nnx, self.lat.nny)
        val, idx = self._global_argmax(np.abs(U - P))
        H0_, S0_ = self._axis_stiffness(self.problem.trial(u_prev))
        H1_, S1_ = self._axis_stiffness(u)
        text = ""
        if idx is not None:
            d, k, l = idx
            # the node left one contact of the axis for the other (one open before, the
            # other after), or one of the two states gives it no solid support at all
            hi0, lo0, hi1, lo1 = H0_[2 * d, k, l], H0_[2 * d + 1, k, l], H1_[2 * d, k, l], \
                H1_[2 * d + 1, k, l]
            flip = (hi0 <= 0 < hi1 and lo1 <= 0 < lo0) or (lo0 <= 0 < lo1 and hi1 <= 0 < hi0)
            weak = min(S0_[idx], S1_[idx]) < self.WEAK * self.K0
        if idx is not None:
            before = self._describe(idx, H0_, S0_, "before the last solve,")
            after = self._describe(idx, H1_, S1_, "after it")
        if idx is not None and (flip or weak):
            text = (f"the last iteration moved {'xy'[idx[0]]} of a node by "
                    f"{val / self.cfg.h0:.3g} h0 ({before}; {after}): it goes from one "
                    f"contact of that axis to the other across an open gap, pushed by the "
                    f"pore pressure alone, and the pressure on the radii of each position "
                    f"pushes it back toward the other, so the staggered loop (MODEL.md "
                    f"section 7) has no fixed point it can reach (the equilibrium would "
                    f"have it float in the gap with zero net pressure force, which no "
                    f"spring resists)")
        elif idx is not None and change > self.OSCILLATING:
            text = (f"the radii still change by {change:.3g} rbar an iteration (largest move "
                    f"{val / self.cfg.h0:.3g} h0, {before}; {after}): the loop oscillates "
                    f"instead of converging, each pressure field opening the solid so far "
                    f"that the next pressure field undoes it (a solid too soft for the "
                    f"staggered loop of MODEL.md section 7 at this load)")
        return self._first(text) or None
