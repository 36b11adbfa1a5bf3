"""Defaults for PETSc sub-solvers, which have no setter in petsc4py: the command line wins."""

from petsc4py import PETSc

#: Networks up to this size (pores) solve their linear systems with an exact factor: the
#: pressure with Cholesky (nested dissection) lagged as the CG preconditioner (2-8
#: iterations a solve, 4x faster than AMG at 80 x 80 here), the solid with ICC, which is
#: exact on its chains of axial springs (one CG iteration). In parallel the factor is
#: PETSc's redundant one: at this size the whole matrix is no bigger than an AMG coarse grid
#: (which GAMG also solves redundantly); 2 ranks ran case A 10-40 % faster with it than
#: with GAMG (pressure) and block Jacobi (solid). Larger networks use GAMG and block Jacobi.
DIRECT_MAX_PORES = 160 * 160

#: On one rank the pressure factor pays up to here: at 256 x 256 (fill_batch 64) a step
#: took 480 ms with the lagged Cholesky against 674 ms with lagged GAMG; at 512 x 512 they
#: tie (3.7 and 3.8 s), and GAMG needs less memory.
SERIAL_DIRECT_MAX_PORES = 256 * 256


def with_defaults(obj, prefix, defaults, at_setup=()):
    """Call ``obj.setFromOptions()`` with ``defaults`` for the options the user did not give.

    Parameters
    ----------
    obj : PETSc.PC or PETSc.KSP or PETSc.SNES
        The solver object, with its options prefix set.
    prefix : str
        That prefix (e.g. ``"pressure_"``).
    defaults : dict
        Option names (without the prefix) and values.
    at_setup : sequence of str
        Keys of ``defaults`` that PETSc reads only when the solver is first set up, at its
        first solve: the inner solver of a redundant preconditioner (``redundant_pc_type``
        and the like), which does not exist before. Removed at ``setFromOptions`` they
        would never be seen (the inner factor was then LU, not the Cholesky asked for).

    Returns
    -------
    callable
        Removes the ``at_setup`` options this call inserted: call it after the first
        solve (a no-op when there are none, and after its first call).
    """
    opts = PETSc.Options(prefix)
    inserted = [k for k in defaults if not opts.hasName(k)]
    for k in inserted:
        opts.setValue(k, defaults[k])
    later = [k for k in inserted if k in at_setup]
    try:
        obj.setFromOptions()
    finally:
        # Options set from code stay in the global database: remove ours again.
        for k in inserted:
            if k not in later:
                opts.delValue(k)

    def release():
        for k in later:
            if opts.hasName(k):
                opts.delValue(k)
        later.clear()

    return release


def no_defaults_to_release():
    """What :func:`with_defaults` returns for a solver that inserted nothing at setup."""


__all__ = ["DIRECT_MAX_PORES", "SERIAL_DIRECT_MAX_PORES", "no_defaults_to_release",
           "with_defaults"]
