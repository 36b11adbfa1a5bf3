"""Which menisci flow: the set update of the pressure solve's semismooth Newton iteration
(MODEL.md section 4), by block principal pivoting.

At a fixed ``P_inj`` the flowing set is the solution of a linear complementarity problem
(the minimiser of a convex energy). A meniscus becomes active when its drive
``dp - Pc`` exceeds ``+SET_BAND Pc``, inactive below ``-SET_BAND Pc``, and keeps its state
inside the band. Updating every violated meniscus at once settles in 2-4 iterations on
most networks but can cycle (seen on viscous-fingering networks, and for hundreds of
iterations on 1024 x 1024 case A); the fall-back of Judice and Pires (1994) flips one
meniscus at a time until the violations fall.
"""

import numpy as np
from mpi4py import MPI

from ..model.physics import meniscus_drive

SET_BAND = 1e-9  # relative activity band of a meniscus (MODEL.md section 4)
#: All-at-once set updates that do not lower the violations below the fewest seen before
#: one meniscus flips at a time (Judice and Pires 1994 use 3).
SET_BLOCK_TRIES = 3


class MeniscusSet:
    """The update rule of the flowing set, with its memory within one set iteration.

    Parameters
    ----------
    mpi : mpi4py communicator
    throat_id : ndarray of int
        ``(4, nx, ny)`` global number of every throat of the owned pores (the same from
        both sides): the order of the one-at-a-time rule.
    """

    def __init__(self, mpi, throat_id):
        self.mpi, self.throat_id = mpi, throat_id
        self.noise_stops = 0  # set iterations ended on a meniscus flipping back (see update)
        self.single_flips = 0  # set updates that flipped one meniscus
        self.start()

    def start(self):
        """Forget the history: a new set iteration begins."""
        self._last_flip = None
        self._fewest, self._tries = np.inf, SET_BLOCK_TRIES

    @property
    def falling(self):
        """Whether the violations still fall with all-at-once updates (no stalled try)."""
        return self._tries == SET_BLOCK_TRIES

    def update(self, active, drive_dp, Pc, meniscus):
        """The next set from the drives; returns ``(set, violated)`` (``violated`` global).

        Block principal pivoting (Judice and Pires 1994): every violated meniscus flips
        at once while that lowers the number of violations below the fewest seen, and for
        up to ``SET_BLOCK_TRIES`` iterations that do not; then only the violated meniscus
        of lowest global throat number flips (Murty's least-index rule, which terminates
        for the P-matrix complementarity problem of a convex energy, where the
        all-at-once update can cycle), until the count falls below the fewest seen again.
        ``violated`` is 0 when the set holds (``active`` is returned as it is).

        Parameters
        ----------
        active : ndarray of bool
            The current set, ``(4, nx, ny)``.
        drive_dp : ndarray
            Pressure difference across every throat from its invaded side.
        Pc : ndarray
            Entry pressures.
        meniscus : ndarray of bool
            Which throats are menisci.
        """
        drive = meniscus_drive(drive_dp, Pc)
        band = SET_BAND * Pc
        new = np.where(drive > band, True, np.where(drive < -band, False, active))
        new &= meniscus
        flip = new != active
        changed = self.mpi.allreduce(int(np.count_nonzero(flip)))
        if changed == 0:
            return active, 0
        if changed < self._fewest:
            self._fewest, self._tries = changed, SET_BLOCK_TRIES
        elif self._tries > 0:
            self._tries -= 1
        else:
            big = np.iinfo(np.int64).max
            ids = np.where(flip, self.throat_id, big)
            first = self.mpi.allreduce(int(ids.min(initial=big)), op=MPI.MIN)
            if first == self._last_flip:
                # It flips straight back: its drive is below what the solves resolve (a
                # 1e4 viscosity contrast leaves errors of 1e-6 P_inj, above the 1e-9 Pc
                # band). Either state carries no flux worth the name: keep this one.
                self.noise_stops += 1
                return active, 0
            self._last_flip = first
            self.single_flips += 1
            new = np.where(flip & (self.throat_id != first), active, new)
        return new, changed


__all__ = ["MeniscusSet", "SET_BAND", "SET_BLOCK_TRIES"]
