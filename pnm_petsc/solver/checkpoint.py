"""What a checkpoint holds, when one may be taken, and how a run continues from one.

A checkpoint is the run file's ``/checkpoint`` group: scalars as its attributes, owned
lattice fields as global datasets (:class:`~.fieldio.FieldIO`), plus the run file's
``/timeseries`` and ``/haines``. Each piece of a simulation saves and restores its own part
(``checkpoint()`` returns ``(scalars, fields)``, ``restore(ck)`` reads them back from a
:class:`CheckpointFile`):

==================  =====================================================================
piece               what it saves
==================  =====================================================================
InvasionState       ``t step P_inj V_out percolated``; ``kind s p p_trapped t_invaded``
RunRecord           the ``couple_*`` counters and percolation; the series and Haines jumps
Radii               ``r``
PressureSolver      ``phi psi`` (the next solve's warm start) and the flowing set
SolidSolver         ``u``
RunClock            ``wall_before``
the run driver      ``next_snapshot`` (its snapshot schedule)
==================  =====================================================================

Checkpoints are taken only at steps where every lagged preconditioner is rebuilt anyway
(:func:`rebuilds_at`): a lagged preconditioner's state cannot be saved, so a restart from
there continues exactly as the uninterrupted run. This module imports no PETSc, so that the
command line can read a checkpoint's configuration before MPI starts.
"""

from ..model.config import RESTART_KEYS, Config, ConfigError, parse_override

#: The preconditioners are rebuilt at every step that is a multiple of this, and
#: checkpoints are taken only there.
CHECKPOINT_STEPS = 10


def rebuilds_at(step):
    """Whether the step after ``step`` steps starts with fresh preconditioners (and a
    checkpoint may be taken once ``step`` steps are done)."""
    return step % CHECKPOINT_STEPS == 0


def collect(pieces):
    """The ``(scalars, fields)`` of a checkpoint from its pieces (collective where a piece's
    scalars are: the clock's)."""
    scalars, fields = {}, {}
    for piece in pieces:
        s, f = piece.checkpoint()
        scalars.update(s)
        fields.update(f)
    return scalars, fields


class CheckpointFile:
    """A run file's checkpoint, open for reading: what the pieces' ``restore`` get.

    Each rank reads only its own block of every field.

    Parameters
    ----------
    path : str
        The run file.
    lattice : Lattice
        The lattice of the run that continues (any number of ranks).

    Attributes
    ----------
    scalars : dict
        The checkpoint's attributes.
    h5 : h5py.File
        The open file (for the series).
    """

    def __init__(self, path, lattice):
        import h5py

        from .fieldio import FieldIO

        self.h5 = h5py.File(path, "r")
        self.scalars = dict(self.h5["checkpoint"].attrs)
        self._io = FieldIO(lattice, parallel=False)

    def field(self, name, kind):
        """This rank's block of checkpoint field ``name`` (``kind``: ``pore`` or ``node``)."""
        return self._io.read(self.h5, f"checkpoint/{name}", kind)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.h5.close()
        return False


def restart_config(path, overrides):
    """The configuration stored in a checkpointed run file, with run-control overrides.

    Parameters
    ----------
    path : str
        A run file with a ``/checkpoint``.
    overrides : sequence of str
        ``key=value`` for keys of :data:`~pnm_petsc.model.config.RESTART_KEYS` only.

    Raises
    ------
    ConfigError
        No checkpoint, an unreadable file, or a key a restart may not change.
    """
    from ..model.config import FIELDS

    try:
        import h5py

        with h5py.File(path, "r") as f:
            if "checkpoint" not in f or "config" not in f:
                raise ConfigError("--restart", f"--restart: {path!r} holds no checkpoint "
                                               "(not a pnm_petsc run file, or written before "
                                               "its first checkpoint)")
            attrs = dict(f["config"].attrs)
    except OSError as exc:
        raise ConfigError("--restart", f"--restart: cannot read {path!r}: {exc}") from None
    d = {k: (v.item() if hasattr(v, "item") else v) for k, v in attrs.items() if k in FIELDS}
    d = {k: (None if isinstance(v, str) and v == "none" else v) for k, v in d.items()}
    if d.get("E") is not None:
        d.pop("E_star", None)  # resolved from E and nu
    for text in overrides:
        key, value = parse_override(text)
        if key not in RESTART_KEYS:
            raise ConfigError(key, f"--set: {key} cannot change on restart (the checkpoint's "
                                   f"physics stays); allowed: {', '.join(RESTART_KEYS)}")
        d[key] = value
    return Config.from_dict(d)


__all__ = ["CHECKPOINT_STEPS", "CheckpointFile", "collect", "rebuilds_at", "restart_config"]
