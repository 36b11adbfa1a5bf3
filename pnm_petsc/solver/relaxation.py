"""Past the end of a path of equilibria, the solid snaps: an overdamped relaxation at the
step's load (docs/model-notes.md, note 15), options ``-couple_relax_max_it`` and
``-couple_relax_monitor``.

Pseudo-transient continuation (Kelley and Keyes 1998) with the coupled Newton's SNES: each
pseudo-time step is a backward-Euler step of ``sigma K(h0) du/dtau = -F(u)``, solved by a
few Newton iterations on ``F(u) + sigma K(h0) (u - u_k)``. Where the quasi-static path ends
(a fold, where the solid snaps; a switch Newton cannot cross) this is the jump of a damped
solid, to the equilibrium its descent reaches.
"""

import numpy as np
from petsc4py import PETSc

from ..model.errors import ConvergenceError

__all__ = ["Relaxation"]


class Relaxation:
    """The snap of :class:`~.coupled_newton.CoupledNewton` past a branch's end.

    Parameters
    ----------
    newton : CoupledNewton
        Whose SNES, residual (with its pseudo-time ``shift`` and ``anchor``) and iterate
        ``X`` it uses.
    """

    #: The first pseudo-time shift (units of K(h0) per displacement: a step as stiff as
    #: one more contact at h0), the pseudo steps at most, Newton iterations a step, and the
    #: shifts past which the steps move nothing (or Newton proper is tried).
    RELAX_SHIFT = 1.0
    RELAX_STEPS = 500
    RELAX_NEWTON_IT = 10
    RELAX_SHIFT_MAX = 1e8
    RELAX_SHIFT_MIN = 1e-6

    def __init__(self, newton):
        self.newton = newton
        opts = PETSc.Options("couple_")
        self.max_it = opts.getInt("relax_max_it", self.RELAX_STEPS)  # <= 0: none
        self.monitor = opts.getBool("relax_monitor", False)
        self.log = None  # (pseudo steps, |F| / F(h0), displacement) of the last one

    def snap(self, good):
        """Relax from the branch's end ``good``: ``(iterations, why not)``, ``why not`` None
        where it reached an equilibrium, "" where it is switched off
        (``-couple_relax_max_it 0``); otherwise the Newton's ``X`` is back at ``good``."""
        if self.max_it <= 0:
            return 0, ""
        try:
            return self.relax(good), None
        except ConvergenceError as stuck:
            self.newton.X.setArray(good)
            return stuck.iterations, stuck.detail

    def relax(self, start):
        """Overdamped relaxation at the step's load from ``start`` to an equilibrium.

        ``sigma`` halves after a pseudo step that converged (times ``|F_(k+1)| / |F_k|``
        where that grew: switched evolution relaxation) and grows tenfold after one that
        did not, so the steps grow into Newton's as the state settles; below
        :attr:`RELAX_SHIFT_MIN` Newton proper is tried.

        Returns
        -------
        int
            Newton iterations.

        Raises
        ------
        ConvergenceError
            No equilibrium within ``-couple_relax_max_it`` (default :attr:`RELAX_STEPS`)
            pseudo-time steps; its detail says how far |F| fell, how far the solid moved,
            and where the residual is largest.
        """
        cn = self.newton
        X, F0, h0 = cn.X, cn.problem.F0, cn.cfg.h0
        X.setArray(start)
        fnorm = first = lowest = cn.true_norm()
        sigma, its, moved, k, reason = self.RELAX_SHIFT, 0, 0.0, 0, 0
        self.log = None
        while k < self.max_it and sigma <= self.RELAX_SHIFT_MAX:
            k += 1
            n, reason = self._pseudo_step(sigma)
            its += n
            new = cn.true_norm()
            if not np.isfinite(new) or new >= 1e9 * F0:
                # past a physical limit (a spring contracted past 2a): shorter steps
                cn.anchor.copy(X)
                sigma *= 10.0
                continue
            moved = cn.largest_move(X.getArray(readonly=True), start) / h0
            if self.monitor:
                PETSc.Sys.Print(f"  relax {k}: shift {sigma:.3e} K(h0), |F| "
                                f"{new / F0:.3e} F(h0), moved {moved:.4g} h0, "
                                f"reason {reason}", comm=X.getComm())
            lowest = min(lowest, new)
            if new <= cn.ATOL * F0:
                self.log = (k, new / F0, moved)
                return its
            # longer steps while they converge; shorter where |F| grows fast, or after a
            # step that did not converge
            sigma *= 0.5 * max(1.0, new / fnorm) if reason > 0 else 10.0
            fnorm = new
            if sigma < self.RELAX_SHIFT_MIN:
                n, norm = self._newton_proper()
                its += n
                if norm is not None:
                    self.log = (k, norm / F0, moved)
                    return its
                sigma = 1e3 * self.RELAX_SHIFT_MIN  # some pseudo steps before the next
        cn.true_norm()  # the residual where it ended, for the message
        where = cn.solid.diagnosis.worst_residual(
            X, cn.F, "it finds no position where that pressure's force vanishes")
        self.log = (k, fnorm / F0, moved)
        raise ConvergenceError(
            "coupled relaxation (couple_ SNES)", reason, its,
            f"{k} pseudo-time steps at the step's load from |F| = {first / F0:.3g} "
            f"F(h0) get |F| down to {lowest / F0:.3g} F(h0) at best and end at "
            f"{fnorm / F0:.3g} F(h0), the solid having moved up to {moved:.3g} h0; "
            f"{where}")

    def _pseudo_step(self, sigma):
        """One backward-Euler pseudo-time step of shift ``sigma`` from the Newton's ``X``:
        ``(iterations, converged reason)``."""
        cn = self.newton
        cn.X.copy(cn.anchor)
        cn.shift = sigma
        try:
            cn.snes.setTolerances(max_it=self.RELAX_NEWTON_IT)
            cn.snes.solve(None, cn.X)
        finally:
            cn.shift = 0.0
            cn.snes.setTolerances(max_it=cn.max_it)
        return cn.snes.getIterationNumber(), cn.snes.getConvergedReason()

    def _newton_proper(self):
        """Newton at the step's load from where the steps have settled: ``(iterations,
        |F| there)``, or ``(iterations, None)`` with ``X`` back where it started."""
        cn = self.newton
        here = cn.X.getArray(readonly=True).copy()
        try:
            its = cn.newton(1.0)
        except ConvergenceError as exc:
            cn.X.setArray(here)
            return exc.iterations, None
        return its, cn.true_norm()
