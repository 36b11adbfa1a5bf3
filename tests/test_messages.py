"""The words of the coupling loop's failures (:mod:`pnm_petsc.solver.messages`)."""

import pytest

from pnm_petsc.model.config import Config
from pnm_petsc.solver import messages

pytestmark = pytest.mark.unit


def test_the_stop_message_says_what_the_evidence_shows():
    # A meniscus switch within the last increment, growing rates (a fold), or neither.
    end = messages.branch_end
    switch = end(0.5, [0.1, 0.1], "", (2, 7, 0.001))
    assert "changed in 2 of its 7 pressure solves" in switch and "kink" in switch
    fold = end(0.5, [0.1, 0.3], "", (0, 7, 0.001))
    assert "folds there" in fold and "grew" in fold and "switch" not in fold
    either = end(0.5, [0.1, 0.1], "", (0, 7, 0.001))
    assert "folds there" in either and "switch of contacts or menisci" in either
    assert "settle" not in either
    relaxed = end(0.5, [0.1, 0.1], "", (0, 7, 0.001), "500 pseudo-time steps ...")
    assert relaxed.startswith(either) and relaxed.endswith(
        "the solid does not settle either (overdamped relaxation: 500 pseudo-time steps ...)")


def test_a_loop_message_names_the_step_and_how_far_it_was_relaxed():
    text = messages.loop_cannot_converge(12, 0.25, "node (3, 4) floats", "")
    assert text == ("step 12: the coupling loop cannot converge (relaxed down to 0.25): "
                    "node (3, 4) floats")
    assert "relaxed" not in messages.loop_cannot_converge(12, 1.0, "why", "")
    warn = messages.loop_at_max_it(3, 100, 2.5e-5, None, "")
    assert "couple_max_it = 100" in warn and "couple_anderson = 10" in warn
    assert "couple_anderson" not in messages.loop_at_max_it(3, 100, 2.5e-5, object(), "")


def test_the_solid_message_says_which_law_failed():
    exc = "mechanics SNES did not converge (reason -6)"
    assert "energy is convex" in messages.solid_without_equilibrium(4, False, exc, "")
    assert "no equilibrium" in messages.solid_without_equilibrium(4, True, exc, "; more")
    assert messages.solid_without_equilibrium(4, True, exc, "; more").endswith("; more")


def test_the_newton_tail_reports_the_branch_or_the_moving_menisci():
    assert messages.newton_failed("x", None, 0) == "; the coupled Newton did not converge " \
                                                   "either (x)"
    assert "menisci move with the deformation" in messages.newton_failed("x", None, 3)
    reached = (0.4, [0.1], "", (0, 3, 0.001))
    assert messages.newton_failed("x", reached, 3).endswith(messages.branch_end(*reached))


def test_rate_and_batch_messages_say_what_to_change():
    assert "raise q or mu_def" in messages.rate_unresolved(7, 1e-15, 123.0)
    assert "raise dt_max" in messages.batch_held_back(Config(fill_batch=16), 10.0)


@pytest.mark.unit
def test_a_soft_stop_starts_with_the_option_to_try():
    from pnm_petsc.model.config import Config
    from pnm_petsc.model.errors import PhysicsError
    from pnm_petsc.running.runner import stop_text

    def first(**kw):
        line = messages.soft_stop_headline(135, Config(**kw), "the coupling loop")
        assert "\n" not in line and line.startswith("the coupling loop found no equilibrium")
        return line

    assert "couple_anderson=10" in first(E_star=15e3, couple_anderson=0)
    assert "couple_newton=true" in first(E_star=15e3, couple_newton=False)
    assert "contact=mindlin" in first(E_star=15e3)  # mixed by default below 100 kPa
    assert "stiffer solid" in first(E_star=15e3, contact="mindlin")

    class Sim:
        step, t = 135, 1.25

    exc = PhysicsError("step 135: the evidence, at length", headline="what to do")
    head, details = stop_text(Sim, exc).split("\n")
    assert head == "error at step 135, t = 1.25 s: what to do"
    assert details == "details: step 135: the evidence, at length"
    assert stop_text(Sim, PhysicsError("plain")) == "error at step 135, t = 1.25 s: plain"
