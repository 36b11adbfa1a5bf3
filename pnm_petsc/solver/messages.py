"""The words of the coupling loop's and the time step's failures, in one place.

Each function returns the sentence of one failure (or warning) from the facts the caller
measured; none computes anything. The sentences that locate a node or a contact come from
:class:`~.diagnosis.SolidDiagnosis`; the model notes cited are in docs/model-notes.md.
"""

#: A continuation increment below this fraction of the way finds no equilibrium beyond
#: (the coupled Newton's, quoted in the messages).
LAM_MIN = 1e-3


def soft_stop_headline(step, cfg, what):
    """The one line a stop of the coupling on a soft solid starts with: what stopped and
    the option to try first (the evidence follows it).

    Parameters
    ----------
    step : int
        The step that stopped.
    cfg : Config
        The run's keys: the option offered is the first of the remedies not already on.
    what : str
        What found no solution (``"the coupling loop"``, ``"the solid's Newton"``).
    """
    if not cfg.couple_anderson:
        hint = "try --set couple_anderson=10 (Anderson mixing of the loop)"
    elif not cfg.couple_newton:
        hint = "try --set couple_newton=true (the coupled Newton past the loop)"
    elif cfg.contact == "normal":
        hint = ("try --set contact=mindlin (its shear stiffness holds the particles the "
                "axial model leaves loose in open gaps), or a stiffer solid (E_star)")
    else:
        hint = "try a stiffer solid (E_star) or a lower rate (q)"
    return (f"{what} found no equilibrium of pressure and solid at step {step} "
            f"(E* = {cfg.E_star:g} Pa): {hint}; the evidence follows")


def rate_unresolved(step, q, P_inj):
    """No flowing meniscus has a positive drive: nothing would ever fill."""
    return (f"step {step}: q = {q:.3g} m3/s is below what the pressure solve "
            f"resolves at P_inj = {P_inj:.6g} Pa (no flowing meniscus has a "
            "positive drive): raise q or mu_def; the capillary limit is reached well "
            "above this rate")


def batch_held_back(cfg, per_step):
    """``fill_batch`` larger than what ``dt_max`` lets a step fill."""
    return (f"fill_batch = {cfg.fill_batch}, but dt_max = {cfg.dt_max:.3g} s "
            f"injects only {per_step:.3g} pore volumes a step (dt_max q / Vp), "
            f"so fewer pores fill a step: raise dt_max to let fill_batch act")


def newton_failed(exc, reached, set_changes):
    """The tail of a loop failure after the coupled Newton failed too."""
    text = f"; the coupled Newton did not converge either ({exc})"
    if reached is not None:
        text += branch_end(*reached)
    elif set_changes:
        text += (": the menisci move with the deformation they cause (the "
                 "throats the pressure opens change which menisci advance, "
                 "and that changes the pressure), so no meniscus set was "
                 "found that is in equilibrium with its own displacement "
                 "(README model note 13)")
    return text


def solid_without_equilibrium(step, mindlin, exc, newton):
    """The solid's Newton failed under the loop's pressures (and the coupled Newton after)."""
    if mindlin:
        what = "the solid found no equilibrium under the pore pressure"
    else:
        # the axial solid's energy is convex and coercive: its equilibrium exists
        what = ("the solid's Newton did not reach its equilibrium under the pore "
                "pressure (which exists: the axial solid's energy is convex), even "
                "with backtracking on that energy")
    return f"step {step}: {what} ({exc}){newton}"


def loop_cannot_converge(step, omega, why, newton):
    """The loop cycles on a node no spring holds, or oscillates (README model note 12)."""
    relaxed = f" (relaxed down to {omega:g})" if omega < 1.0 else ""
    return f"step {step}: the coupling loop cannot converge{relaxed}: {why}{newton}"


def loop_at_max_it(step, max_it, change, mixed, newton):
    """The warning of a step whose loop ran out of iterations (and the run goes on)."""
    hint = "" if mixed else "; couple_anderson = 10 accelerates a slow loop"
    return (f"step {step}: coupling loop hit couple_max_it = {max_it} (radius change "
            f"{change:.2e} rbar{hint}){newton}")


def branch_end(lam, rates, weakest, switches=(0, 0, 0.0), relaxed=""):
    """Why the continuation of the coupled Newton stopped at ``lam`` (model note 13), and
    (``relaxed``) why the relaxation from there found no equilibrium either (model note 15).

    The evidence decides the wording: a meniscus set that changed within the last,
    smallest increment is a switch (a kink of the residual Newton did not cross);
    displacement rates that grew are a fold; otherwise both stay possible.
    """
    return path_end(lam, rates, weakest, switches) + (
        f"; let go at the step's load from there, the solid does not settle either "
        f"(overdamped relaxation: {relaxed})" if relaxed else "")


def path_end(lam, rates, weakest, switches):
    """The continuation's part of :func:`branch_end`."""
    text = (f": the equilibria connected to the step's start end at {lam:.3g} of the way "
            f"from the pore-pressure force of the last equilibrium to this step's (Newton "
            f"finds none within {LAM_MIN:g} beyond it")
    grew = len(rates) >= 2 and rates[-1] > 1.5 * rates[0]
    if grew:
        text += ("; the displacement per unit of the way grew over the last increments, "
                 + ", ".join(f"{r:.3g}" for r in rates) + " h0")
    if weakest:
        text += f"; there {weakest}"
    changed, solves, dlam = switches
    if changed:
        text += (f"; within the last increment ({dlam:.2g} of the way) the set of moving "
                 f"menisci changed in {changed} of its {solves} pressure solves")
    text += ")"
    snap = ("the solid would snap, a jump no quasi-static step follows: where a contact "
            "unloads to h = 0, it would snap open; with Mindlin contacts, where one "
            "reaches full slip, it would slide")
    if changed:
        return text + (": a meniscus starts or stops moving right there, where the "
                       "residual has a kink (its derivative jumps); Newton does not "
                       "cross it, so the path goes on, if at all, only through that "
                       "switch, or folds at it (" + snap + ")")
    if grew:
        return text + f": the path of equilibria folds there ({snap})"
    return (text + f": the path of equilibria folds there ({snap}) or goes on only "
            "through a switch of contacts or menisci that Newton cannot cross")


__all__ = ["LAM_MIN", "batch_held_back", "branch_end", "loop_at_max_it",
           "loop_cannot_converge", "newton_failed", "path_end", "rate_unresolved",
           "soft_stop_headline", "solid_without_equilibrium"]
