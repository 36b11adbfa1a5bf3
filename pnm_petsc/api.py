"""The Python API: configure, run, step through and plot runs from a Python session.

Everything public here is also an attribute of :mod:`pnm_petsc` (``pnm_petsc.run``,
``pnm_petsc.Simulation``, ...), loaded on first use: ``import pnm_petsc`` imports neither
PETSc nor MPI, and importing this module does not either. PETSc is initialised by the
first call that needs it (:func:`run`, :class:`Simulation`), unless the caller has done so
already (``petsc4py.init([...])`` first is how to give global options such as
``-log_view``). The guide is ``docs/api.md``.

Every call that runs something is collective over its communicator: under
``mpiexec -n N`` every rank makes the same calls with the same arguments.
"""

import os
import shlex
import threading
import types
from collections.abc import Mapping

import numpy as np

from .model.config import Config, ConfigError, case_names, toml_value
from .model.errors import ConvergenceError, PhysicsError, PnmError
from .model.version import __version__
from .post.plotting import compare, plot
from .post.reader import RunFile
from .post.result import Result, ResultSnapshot, haines_table
from .solver.gather import check_names

__all__ = ["Config", "ConfigError", "ConvergenceError", "PhysicsError", "Result",
           "ResultSnapshot", "RunFile", "Simulation", "State", "case_names", "compare",
           "plot", "resume", "run", "__version__"]

#: Pores invaded at the start: the four at the centre (MODEL.md section 4).
_INLET_PORES = 4


# ------------------------------------------------------------------ set-up
def as_config(cfg):
    """A :class:`Config` from a Config, a case name or file, or a mapping of keys.

    Raises
    ------
    ConfigError
        As :meth:`Config.from_case` and :meth:`Config.from_dict`.
    TypeError
        Anything else.
    """
    if isinstance(cfg, Config):
        return cfg
    if isinstance(cfg, str | os.PathLike):
        return Config.from_case(cfg)
    if isinstance(cfg, Mapping):
        return Config.from_dict(cfg)
    raise TypeError(f"expected a Config, a case name or file, or a mapping of configuration "
                    f"keys, got {type(cfg).__name__}")


def petsc_comm(comm=None):
    """The PETSc communicator for ``comm``, initialising PETSc if nothing has yet.

    Parameters
    ----------
    comm : mpi4py or petsc4py communicator, optional
        Default: ``COMM_WORLD``.
    """
    from .running.entry import init_petsc

    init_petsc()
    from petsc4py import PETSc

    if comm is None:
        return PETSc.COMM_WORLD
    if isinstance(comm, PETSc.Comm):
        return comm
    from mpi4py import MPI

    if isinstance(comm, MPI.Comm):
        return PETSc.Comm(comm)
    raise TypeError(f"comm must be an mpi4py or petsc4py communicator, got "
                    f"{type(comm).__name__}")


# ------------------------------------------------------------------ stepping
class State:
    """A simulation after a step, as this rank sees it (:meth:`Simulation.steps` yields it).

    The scalars are the same on every rank and stay valid: ``step``, ``t`` (s), ``dt``
    (s), ``PV`` (injected pore volumes), ``P_inj`` (Pa), ``S`` (saturation),
    ``percolated``, ``n_invaded``, ``n_trapped``, ``n_open``, and ``values``, the step's
    whole row of the time series (``{}`` before the first step).

    The fields are this rank's block, as numpy arrays in global ``[i, j]`` order: ``s``,
    ``p``, ``trapped``, ``t_invaded`` ``(nx, ny)`` (pores ``pore_block`` of the global
    ``(Nx, Ny)``), ``u``, ``r``, ``open`` ``(nnx, nny, 2)`` (nodes ``node_block``;
    component ``d`` of ``r`` and ``open`` is the x- or y-edge leaving the node). Each is a
    copy, made when first read, and owned by the caller; like :meth:`gather` it can be read
    only while the state is current (until the simulation steps on), else RuntimeError.
    """

    def __init__(self, sim):
        self._sim = sim
        self._step = sim.step
        self._fields = {}
        series = sim.record.series
        self.values = {k: v[-1] for k, v in series.items()} if series["t"] else {}
        self.step, self.t, self.PV = sim.step, sim.t, sim.pv
        self.P_inj, self.percolated = sim.P_inj, sim.percolated
        n = sim.n_pores
        self.dt = self.values.get("dt", 0.0)
        self.S = self.values.get("S", _INLET_PORES / n)
        self.n_invaded = self.values.get("n_invaded", _INLET_PORES)
        self.n_trapped = self.values.get("n_trapped", 0)
        self.n_open = self.values.get("n_open", 0)
        lat = sim.lat
        self.rank, self.size = lat.mpi.rank, lat.mpi.size
        self.pore_block = (slice(lat.xs, lat.xe), slice(lat.ys, lat.ye))
        nxs, nxe, nys, nye = lat.node_ranges
        self.node_block = (slice(nxs, nxe), slice(nys, nye))

    def __repr__(self):
        return (f"State(step={self.step}, t={self.t:.6g}, PV={self.PV:.4g}, "
                f"P_inj={self.P_inj:.6g}, S={self.S:.4g}, percolated={self.percolated})")

    @property
    def current(self):
        """Whether the simulation is still at this state (its fields can be read)."""
        return self._sim.step == self._step and not self._sim.destroyed

    def _check_current(self, what):
        if not self.current:
            now = "closed" if self._sim.destroyed else f"at step {self._sim.step}"
            raise RuntimeError(f"{what} of the state of step {self._step}: the simulation is "
                               f"{now}; read the fields inside the loop (they are copies)")

    def _block(self, name):
        if name not in self._fields:
            self._check_current(f"field {name!r}")
            from .solver.gather import owned

            pores, nodes = owned(self._sim)
            if name in pores:
                block = np.array(pores[name])
            else:
                block = np.moveaxis(nodes[name], 0, -1).copy()
            self._fields[name] = block
        return self._fields[name]

    s = property(lambda self: self._block("s"), doc="Pore saturation ``(nx, ny)``.")
    p = property(lambda self: self._block("p"), doc="Pore pressure (Pa) ``(nx, ny)``.")
    trapped = property(lambda self: self._block("trapped"),
                       doc="Trapped pores (int8 0/1) ``(nx, ny)``.")
    t_invaded = property(lambda self: self._block("t_invaded"),
                         doc="Time each pore was invaded (s; inf: not yet) ``(nx, ny)``.")
    u = property(lambda self: self._block("u"),
                 doc="Node displacement (m) ``(nnx, nny, 2)``.")
    r = property(lambda self: self._block("r"),
                 doc="Throat radii (m) of the x- and y-edges of each node ``(nnx, nny, 2)``.")
    open = property(lambda self: self._block("open"),
                    doc="Open contacts (int8 0/1) of the x- and y-edges ``(nnx, nny, 2)``.")

    def gather(self, name):
        """One field of the whole network on rank 0; collective.

        Parameters
        ----------
        name : str
            ``s``, ``p``, ``trapped``, ``t_invaded`` (``(Nx, Ny)``), ``u``, ``r``, ``open``
            (``(Nx+1, Ny+1, 2)``), ``r_x``, ``open_x`` (``(Nx, Ny+1)``) or ``r_y``,
            ``open_y`` (``(Nx+1, Ny)``): the run file's names and shapes.

        Returns
        -------
        numpy.ndarray or None
            The array on rank 0, None on the other ranks.

        Raises
        ------
        KeyError
            An unknown name (on every rank, before any communication).
        RuntimeError
            The simulation has stepped on since this state.
        """
        check_names([name])
        self._check_current(f"gather({name!r})")
        from .solver.gather import gather

        return gather(self._sim, [name])[name]


class Simulation:
    """A run to step through from Python: watch it, record it, stop it when you like.

    Parameters
    ----------
    cfg : Config, str or mapping
        The configuration (a case name or file, or a mapping of keys, is turned into one).
    comm : mpi4py or petsc4py communicator, optional
        The ranks the network is distributed over; default ``COMM_WORLD``.
    petsc_options : mapping, str or sequence of str, optional
        Options of the two solvers, with their prefixes: ``{"pressure_ksp_type": "cg",
        "pressure_pc_type": "gamg"}`` or ``"-pressure_pc_type gamg -mech_snes_monitor"``
        (a value of None or True gives a flag). They are in PETSc's options database only
        while this simulation's solvers read them.
    observers : sequence, optional
        Observers of the run driver (:mod:`pnm_petsc.solver.driver`): objects with
        ``snapshot(sim, label)`` (percolation, every ``snapshot_pv``, the end) and/or
        ``after_step(driver)``, told as :meth:`steps` goes.

    Notes
    -----
    Collective: every rank of ``comm`` makes it and steps it alike. Nothing is written to
    disk (``pnm_petsc.run(cfg, out=...)`` writes a run file). The solver state is freed by
    :meth:`close` (or a ``with`` block).
    """

    def __init__(self, cfg, comm=None, petsc_options=None, observers=()):
        self.cfg = as_config(cfg)
        self.comm = petsc_comm(comm)
        from .solver.driver import RunDriver
        from .solver.options import OptionsScope
        from .solver.simulation import Simulation as SolverSimulation

        self._options = OptionsScope(petsc_options)
        with self._options:
            self._sim = SolverSimulation(self.cfg, self.comm)
        self._driver = RunDriver(self._sim, observers)
        self.rank, self.size = self._sim.lat.mpi.rank, self._sim.lat.mpi.size

    def __repr__(self):
        what = "closed" if self._sim.destroyed else f"step {self._sim.step}"
        return (f"<Simulation {self.cfg.name!r} {self.cfg.Nx} x {self.cfg.Ny} on "
                f"{self.size} rank(s), {what}>")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _open(self):
        if self._sim.destroyed:
            raise RuntimeError("the simulation is closed")
        return self._sim

    @property
    def state(self):
        """The current :class:`State`."""
        return State(self._open())

    @property
    def done(self):
        """Whether the run meets its stop rule (``stop``, ``max_steps``)."""
        return self._open().done()

    def steps(self, callback=None):
        """Step to the stop rule, yielding the :class:`State` after every step.

        Parameters
        ----------
        callback : callable, optional
            ``callback(state)`` after every step, before the state is yielded.

        Yields
        ------
        State

        Raises
        ------
        ConvergenceError, PhysicsError
            A step failed (on every rank together); the simulation stays at the last good
            step, to inspect.

        Notes
        -----
        Leaving the loop early (``break``) leaves the simulation where it is: a later
        ``steps()`` continues from there.
        """
        sim = self._open()
        loop = self._driver.steps()
        while True:
            with self._options:
                try:
                    next(loop)
                except StopIteration:
                    return
            state = State(sim)
            if callback is not None:
                callback(state)
            yield state

    def run(self, callback=None):
        """Step to the stop rule (``callback(state)`` after every step); the summary."""
        for _ in self.steps(callback):
            pass
        return self.summary()

    def summary(self):
        """The run summary so far (MODEL.md section 9; as ``/summary``); collective."""
        return self._open().summary()

    @property
    def timeseries(self):
        """The time series so far: ``name -> (steps,)`` array (as ``/timeseries``)."""
        return {k: np.asarray(v) for k, v in self._open().record.series.items()}

    @property
    def haines(self):
        """The Haines jumps so far: ``step, t, P_before, P_after, drop -> (n,)`` arrays."""
        return haines_table(self._open().record.haines)

    def gather(self, name):
        """:meth:`State.gather` of the current state; collective."""
        return self.state.gather(name)

    def close(self):
        """Free the PETSc objects (collective); the states' fields cannot be read after."""
        if not self._sim.destroyed:
            self._sim.destroy()


# ------------------------------------------------------------------ run
def _progress_hook(progress, root):
    """``hook(sim)`` for the solver's loop from ``run``'s ``progress`` (None: nothing)."""
    if progress is None or progress is False:
        return None
    if callable(progress):
        from .solver.driver import EveryStep

        return EveryStep(lambda sim: progress(State(sim)))
    if isinstance(progress, bool | int | float):
        every = 5.0 if progress is True else float(progress)
        if not every >= 0:
            raise ValueError(f"progress must be >= 0 seconds, got {progress!r}")
        from .running.progress import Progress

        return Progress(every, root) if every > 0 else None
    raise TypeError(f"progress must be None, a number of seconds or a callable, got "
                    f"{type(progress).__name__}")


def run(cfg, out=None, comm=None, progress=None, petsc_options=None):
    """Run a configuration to its stop rule and return the result.

    Parameters
    ----------
    cfg : Config, str or mapping
        The configuration (a case name or file, or a mapping of keys, is turned into one).
    out : str or os.PathLike, optional
        Run file to write, as ``python -m pnm_petsc --out`` writes it (snapshots,
        checkpoints, atomic publication, the ParaView file next to it). None: nothing is
        written and the result is kept in memory.
    comm : mpi4py or petsc4py communicator, optional
        Default ``COMM_WORLD``. PETSc is initialised here if nothing has yet.
    progress : None, float or callable, optional
        None (default): quiet. A number: a progress line on rank 0 every that many
        seconds (as ``--progress``; True: 5). A callable: ``progress(state)`` after every
        step on every rank, with the :class:`State`.
    petsc_options : mapping, str or sequence of str, optional
        Options of the two solvers (prefixes ``pressure_`` and ``mech_``), as
        :class:`Simulation` takes them; in PETSc's database for this run only.

    Returns
    -------
    RunFile or Result
        ``RunFile(out)``, open on every rank, if ``out`` is given; else a :class:`Result`
        (scalars and series on every rank, fields on rank 0).

    Raises
    ------
    ConfigError
        A bad configuration, or an ``out`` that cannot be written.
    ConvergenceError, PhysicsError
        The run failed (on every rank); ``err.result`` is what was done (the run file,
        published with status ``failed``, or the in-memory result).
    pnm_petsc.running.control.Interrupted
        SIGTERM or SIGUSR1 arrived (a batch system's warning): a checkpoint is in ``out``
        (``err.result``); ``python -m pnm_petsc --restart OUT`` continues it.
    """
    cfg = as_config(cfg)
    if out is not None:
        out = os.fspath(out)
        _check_out(out, cfg)
    comm = petsc_comm(comm)
    hook = _progress_hook(progress, comm.tompi4py().rank == 0)
    if out is None:
        return _run_in_memory(cfg, comm, hook, petsc_options)
    return _run_to_file(cfg, out, comm, hook, petsc_options)


def _check_out(out, cfg):
    from .running.outpath import check_out

    try:
        check_out(out, cfg)
    except ConfigError as err:
        # the command line's checks of --out, told as the argument's name here
        raise ConfigError("out", "out" + err.message.removeprefix("--out")) from None


def _run_in_memory(cfg, comm, hook, petsc_options):
    from .running.keeper import Keeper

    with Simulation(cfg, comm, petsc_options) as sim:
        solver = sim._sim
        keeper = Keeper(solver)
        sim._driver.observers += [keeper] + ([hook] if hook is not None else [])
        try:
            for _ in sim.steps():
                pass
        except PnmError as exc:
            exc.result = keeper.result(solver, "failed", f"step {solver.step}, "
                                                         f"t = {solver.t:.6g} s: {exc}")
            raise
        return keeper.result(solver)


#: Stands in for a run control whose signal handlers are installed elsewhere: handlers
#: can only be installed from the main thread, so a run in another thread gets none.
_NO_SIGNALS = types.SimpleNamespace(signum=0)


def _run_to_file(cfg, out, comm, hook, petsc_options, restart=None, argv=None):
    from .model.errors import EXIT_OK
    from .running.runner import execute

    if argv is None:
        # The provenance's command line is the one that repeats this run.
        argv = ["run", *(w for o in cfg.to_overrides() for w in ("--set", shlex.quote(o))),
                "--out", shlex.quote(out)]
    from .solver.options import OptionsScope

    main = threading.current_thread() is threading.main_thread()
    with OptionsScope(petsc_options):
        outcome = execute(cfg, out, comm, restart, argv=argv, verbose=False, progress=hook,
                          signals=None if main else _NO_SIGNALS)
    if outcome.status != EXIT_OK:
        exc = outcome.exception or PnmError(outcome.error)
        exc.result = RunFile(out)
        raise exc
    return RunFile(out)


def resume(path, comm=None, progress=None, petsc_options=None, **run_control):
    """Continue the run checkpointed in a run file, as ``python -m pnm_petsc --restart``.

    Parameters
    ----------
    path : str or os.PathLike
        A run file holding a checkpoint: one stopped by a signal or a wall-time kill
        (status ``checkpoint``), or a failed run (to go on with other run control).
    comm, progress, petsc_options
        As for :func:`run`; any number of ranks.
    **run_control
        Run-control keys to change (``stop``, ``max_steps``, ``snapshot_pv``,
        ``checkpoint_every_s``, ``couple_max_it``: what the command line's ``--set`` may
        change on a restart); the physics is the checkpoint's.

    Returns
    -------
    RunFile
        ``RunFile(path)``, open on every rank, the run continued into the same file.

    Raises
    ------
    ConfigError
        Not a checkpointed run file, or a key that cannot change on a restart.
    ConvergenceError, PhysicsError, pnm_petsc.running.control.Interrupted
        As for :func:`run`.
    """
    from .solver.checkpoint import restart_config

    path = os.fspath(path)
    overrides = [f"{k}={toml_value(v)}" for k, v in run_control.items()]
    cfg = restart_config(path, overrides)
    comm = petsc_comm(comm)
    hook = _progress_hook(progress, comm.tompi4py().rank == 0)
    argv = ["--restart", shlex.quote(path),
            *(w for o in overrides for w in ("--set", shlex.quote(o)))]
    return _run_to_file(cfg, path, comm, hook, petsc_options, restart=path, argv=argv)
