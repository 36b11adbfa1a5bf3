"""Verification and validation report: ``mpiexec -n 2 python -m pnm_petsc.verify``.

Eight checks (issue #8; the seventh from issue #15, the eighth from issue #27), each a
module with ``plan(sizes)`` (the runs it needs, farmed over groups of ranks) and
``evaluate(results, sizes, figdir)`` (a :class:`~.report.CheckResult`):

1. ``ip`` (:mod:`.check_ip`): the invasion-percolation limit against :mod:`.ipref`;
2. ``fingering`` (:mod:`.check_fingering`): viscous fingering and stable displacement;
3. ``regimes`` (:mod:`.check_regimes`): a log Ca - log Mo map against Lenormand (1988);
4. ``publication`` (:mod:`.check_publication`): MODEL.md section 11 items 1-6;
5. ``lab`` (:mod:`.check_lab`): the laboratory cell, water and mineral oil into water;
6. ``conservation`` (:mod:`.check_conservation`): volume balance, 1 vs N ranks, fill_batch;
7. ``steprule`` (:mod:`.check_steprule`): the ``fill_tol`` window against one pore a step;
8. ``faster`` (:mod:`.check_faster`): the staggered coupling and the front rule against one
   pore a step, with issue #27's criteria.

Importing the package has no side effects (PETSc is initialised by ``__main__``); the pure
pieces (:mod:`.ipref`, :mod:`.measures`, :mod:`.classify`, :mod:`.report`) need only numpy,
scipy and (for figures) matplotlib.

May import: every subpackage (:mod:`pnm_petsc.model`, :mod:`~pnm_petsc.post`,
:mod:`~pnm_petsc.solver`, :mod:`~pnm_petsc.running`); nothing imports it but its own
``__main__`` and the tests.
"""
