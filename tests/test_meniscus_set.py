"""Which menisci flow: the set update of the pressure solve (block principal pivoting)."""

import numpy as np
import pytest
from mpi4py import MPI

from pnm_petsc.solver.meniscus_set import SET_BAND, SET_BLOCK_TRIES, MeniscusSet

pytestmark = pytest.mark.unit

N = 8


def _rule():
    # throat numbers in reverse order of the array, so that "lowest number" is not "first"
    return MeniscusSet(MPI.COMM_SELF, np.arange(N, dtype=np.int64)[::-1].copy())


def _want(*on):
    w = np.zeros(N, bool)
    w[list(on)] = True
    return w


class _Set:
    """The flowing set as the solver iterates it: update from drives asking for ``want``."""

    def __init__(self, rule):
        self.rule, self.active = rule, np.zeros(N, bool)
        self.Pc, self.meniscus = np.ones(N), np.ones(N, bool)

    def update(self, want):
        dp = np.where(want, 2.0, 0.0)  # drive dp - Pc = +1 or -1
        new, violated = self.rule.update(self.active, dp, self.Pc, self.meniscus)
        assert violated == np.count_nonzero(want != self.active)
        flips = np.flatnonzero(new != self.active)
        self.active = new
        return list(flips)


def test_blocks_flip_while_violations_fall_then_one_at_a_time():
    # Judice and Pires: all violated menisci flip together while the count of violations
    # falls below the fewest seen, or for SET_BLOCK_TRIES updates that do not; then the one
    # of lowest throat number alone, until the count falls again.
    rule = _rule()
    s = _Set(rule)
    assert s.update(_want(0, 1, 2, 3)) == [0, 1, 2, 3]  # 4 violated, fewer than ever
    assert rule.falling
    # no fewer than 4 violated: blocks all the same, for SET_BLOCK_TRIES updates
    assert s.update(_want(4, 5)) == [0, 1, 2, 3, 4, 5]  # 6 violated
    assert not rule.falling
    assert s.update(_want(0, 1, 2, 3, 4, 5)) == [0, 1, 2, 3]  # 4
    assert s.update(_want(4, 5)) == [0, 1, 2, 3]  # 4
    assert rule.single_flips == 0 and SET_BLOCK_TRIES == 3
    # out of tries, still 4: only the lowest throat number of the violated (index 3)
    assert s.update(_want(0, 1, 2, 3, 4, 5)) == [3] and rule.single_flips == 1
    # 1 violated, fewer than ever: blocks again, with fresh tries
    assert s.update(_want(3, 4, 5, 7)) == [7]
    assert rule.falling and rule.single_flips == 1


def test_a_set_that_holds_is_returned_as_it_is():
    s = _Set(_rule())
    s.update(_want(2, 5))
    new, violated = s.rule.update(s.active, np.where(_want(2, 5), 2.0, 0.0), s.Pc,
                                  s.meniscus)
    assert violated == 0 and new is s.active


def test_drives_inside_the_band_keep_their_state():
    # MODEL.md section 4: active above +1e-9 Pc, inactive below -1e-9 Pc, unchanged between.
    rule, Pc = _rule(), np.full(N, 1e3)
    active = _want(0, 1)
    dp = Pc + np.array([-0.5, 0.5, -0.5, 0.5, -3, 3, 0, 0]) * SET_BAND * Pc
    new, violated = rule.update(active, dp, Pc, np.ones(N, bool))
    assert violated == 1  # only 5 (4 asks to be off, which it is)
    np.testing.assert_array_equal(new, _want(0, 1, 5))


def test_a_meniscus_flipping_straight_back_ends_the_iteration():
    # Out of tries, the one meniscus flipped last is asked to flip back with as many
    # violations as before: its drive is below what the solves resolve, and the iteration
    # keeps the set it has (noise_stops counts it).
    rule = _rule()
    s = _Set(rule)
    for want in (_want(0, 1, 2, 3), _want(4, 5), _want(0, 1, 2, 3, 4, 5), _want(4, 5)):
        s.update(want)
    assert s.update(_want(0, 1, 2, 3, 4, 5)) == [3]  # lowest throat number: index 3
    kept = s.active.copy()
    dp = np.where(_want(0, 1, 2, 4, 5), 2.0, 0.0)  # 0, 1, 2 on and 3 back off: 4 violated
    new, violated = rule.update(s.active, dp, s.Pc, s.meniscus)
    assert (violated, rule.noise_stops) == (0, 1)
    np.testing.assert_array_equal(new, kept)
