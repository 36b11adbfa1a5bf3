"""Words of a command line: which are PETSc options, which are numbers (no MPI, no PETSc).

Shared by the entry points (``python -m pnm_petsc``, ``python -m pnm_petsc.verify``), which
split their arguments before MPI starts, and by the options scope of the solvers, which
reads a string of PETSc options the same way.
"""


def is_number(text):
    """Whether ``text`` parses as a float (``-1e-3`` is a value, not an option)."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def split_petsc_args(argv):
    """Split ``argv`` into ``(ours, petsc)``: PETSc options start with one dash.

    A PETSc option takes the next word as its value unless that word is itself an option.
    """
    ours, petsc = [], []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a.startswith("-") and not a.startswith("--") and a != "-h" and len(a) > 1 \
                and not is_number(a):
            petsc.append(a)
            if i + 1 < len(argv) and (not argv[i + 1].startswith("-") or is_number(argv[i + 1])):
                petsc.append(argv[i + 1])
                i += 1
        else:
            ours.append(a)
        i += 1
    return ours, petsc


__all__ = ["is_number", "split_petsc_args"]
