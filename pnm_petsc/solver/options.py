"""PETSc options, in one scope: a run's options, defaults that the user's options override,
and the two choices every solver of the package makes the same way (which preconditioner
a network of this size gets, and how long a lagged one is kept).

Precedence, lowest first: the defaults a solver sets in code (``ksp.setType`` ...), the
defaults of :func:`with_defaults` (sub-solver options petsc4py has no setter for), then
the options of the run (:class:`OptionsScope`: the API's and verify's ``petsc_options``)
and the command line. Every solver calls ``setFromOptions`` last, so the user wins.
"""

import shlex
from collections.abc import Mapping

from petsc4py import PETSc

from ..model.cmdline import is_number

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

#: The axial solid's Jacobian is a set of independent tridiagonal chains, which ICC factors
#: exactly with no fill: on several ranks its redundant factor (the whole matrix on every
#: rank, 36 bytes a node) solves in one CG iteration where block Jacobi, which cuts the
#: chains at the ranks' borders, takes 10-13. Measured on 2 ranks (case A, 2026-12-21,
#: load 1.6-2.0 of the run itself): 256 x 256 (fill_batch 64, 20 steps) 0.107 -> 0.081 s of
#: solid a step, 67 -> 5.4 linear iterations; 1024 x 1024 (fill_batch 1024, 5 steps)
#: 2.84 -> 2.22 s, 88 -> 8.2. Beyond this size the replicated factor's memory grows with
#: the whole network on every rank.
SOLID_REDUNDANT_MAX_PORES = 1024 * 1024


def factor_choice(pores, ranks, serial_max=DIRECT_MAX_PORES, parallel_max=DIRECT_MAX_PORES):
    """Whether a network of ``pores`` on ``ranks`` ranks solves with an exact factor.

    The one rule both physics and the coupled Newton follow (the measurements are at
    :data:`DIRECT_MAX_PORES`).

    Parameters
    ----------
    pores : int
        ``Nx * Ny``.
    ranks : int
        Ranks of the run.
    serial_max : int, optional
        The largest network factored on one rank (the pressure's is
        :data:`SERIAL_DIRECT_MAX_PORES`).
    parallel_max : int, optional
        The largest network factored redundantly on several ranks (the axial solid's is
        :data:`SOLID_REDUNDANT_MAX_PORES`).

    Returns
    -------
    str or None
        ``"serial"`` (a factor on the one rank), ``"redundant"`` (PETSc's redundant
        factor on every rank) or None (an iterative preconditioner).
    """
    if ranks == 1:
        return "serial" if pores <= serial_max else None
    return "redundant" if pores <= parallel_max else None


class LagBudget:
    """When a lagged preconditioner is rebuilt: once the iterations it has cost beyond the
    count right after its last build exceed ``budget`` (counted in iterations, so the
    decision is deterministic and the same on every rank).

    Parameters
    ----------
    budget : int
        Extra iterations allowed; 0 or less rebuilds at every use.
    """

    def __init__(self, budget):
        self.budget = int(budget)
        self.need_setup = True
        self.base_its, self.excess_its, self.setups = 1, 0, 0

    @property
    def enabled(self):
        """Whether the preconditioner is lagged at all."""
        return self.budget > 0

    def refresh(self):
        """Rebuild at the next use (a checkpointable step, or after a failure)."""
        self.need_setup = True

    def take(self):
        """Whether the next use builds the preconditioner afresh (and note that it does)."""
        fresh = self.need_setup or not self.enabled or self.excess_its > self.budget
        self.need_setup = False
        return fresh

    def record(self, its, fresh):
        """Count a solve of ``its`` iterations made with a fresh or a lagged preconditioner."""
        if fresh:
            self.base_its, self.excess_its = max(its, 1), 0
            self.setups += 1
        else:
            self.excess_its += max(its - self.base_its, 0)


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


def set_from_options(obj, prefix, defaults=None, at_setup=()):
    """``setFromOptions`` with ``defaults`` if there are any; the release callable of
    :func:`with_defaults` (:func:`no_defaults_to_release` when there is nothing to release)."""
    if not defaults:
        obj.setFromOptions()
        return no_defaults_to_release
    return with_defaults(obj, prefix, defaults, at_setup=at_setup)


class TemporaryOption:
    """One option of a prefix set for a ``with`` block, then as it was (petsc4py 3.18 has
    no setter for some solver parts, the line search type among them).

    Parameters
    ----------
    prefix, name, value : str
    """

    def __init__(self, prefix, name, value):
        self.opts, self.name, self.value = PETSc.Options(prefix), name, value
        self.before = None  # the value it had (None: not set), once entered

    def __enter__(self):
        has = self.opts.hasName(self.name)
        self.before = self.opts.getString(self.name) if has else None
        self.opts.setValue(self.name, self.value)
        return self

    def __exit__(self, *exc):
        if self.before is None:
            self.opts.delValue(self.name)
        else:
            self.opts.setValue(self.name, self.before)
        return False


def option_items(options):
    """``[(name, value)]`` from a mapping or a command line (a string or its words).

    Names go without the leading dash; a value of None or True makes a flag (no value).

    Raises
    ------
    ValueError
        A word that is not an option name where one is expected, or an empty name.
    """
    if options is None:
        return []
    if isinstance(options, Mapping):
        pairs = list(options.items())
    else:
        words = shlex.split(options) if isinstance(options, str) else [str(w) for w in options]
        pairs, i = [], 0
        while i < len(words):
            name = words[i]
            if not name.startswith("-") or is_number(name):
                raise ValueError(f"petsc_options: {name!r} is not an option name "
                                 "(PETSc options start with '-')")
            # as on the command line: the next word is the value unless it is an option
            nxt = words[i + 1] if i + 1 < len(words) else None
            value = nxt if nxt is not None and (not nxt.startswith("-") or is_number(nxt)) \
                else None
            pairs.append((name, value))
            i += 1 if value is None else 2
    items = []
    for name, value in pairs:
        key = str(name).lstrip("-")
        if not key:
            raise ValueError(f"petsc_options: empty option name {name!r}")
        if value is None or value is True:
            items.append((key, None))
        else:
            items.append((key, "false" if value is False else str(value)))
    return items


class OptionsScope:
    """A run's PETSc options in the global database while its solvers read them, and gone
    after: each ``with`` block puts them in and restores what was there before.

    Options set from code stay in the database, where every later solver would read them;
    the Python API and the verification give each run its own options this way.

    Parameters
    ----------
    options : mapping, str, sequence of str or None
        ``{"pressure_pc_type": "gamg"}`` or ``"-pressure_pc_type gamg -mech_snes_monitor"``
        (see :func:`option_items`).
    """

    def __init__(self, options):
        self.items = option_items(options)
        self._saved = []

    def __enter__(self):
        if self.items:
            db = PETSc.Options()
            before = db.getAll()
            self._saved = [(k, k in before, before.get(k)) for k, _ in self.items]
            for k, v in self.items:
                db.setValue(k, v)
        return self

    def __exit__(self, *exc):
        if self._saved:
            db = PETSc.Options()
            for k, had, old in reversed(self._saved):
                if had:
                    db.setValue(k, old)
                else:
                    db.delValue(k)
            self._saved = []
        return False


__all__ = ["DIRECT_MAX_PORES", "SERIAL_DIRECT_MAX_PORES", "SOLID_REDUNDANT_MAX_PORES",
           "LagBudget", "OptionsScope",
           "TemporaryOption", "factor_choice", "no_defaults_to_release", "option_items",
           "set_from_options", "with_defaults"]
