"""pnm_petsc: viscous injection into soft, disordered porous media, on PETSc.

The Python API (docs/api.md)::

    import pnm_petsc
    cfg = pnm_petsc.Config.from_case("small", lam=0.5)
    result = pnm_petsc.run(cfg)                  # or run(cfg, out="small.h5"): a RunFile
    pnm_petsc.resume("small.h5")                 # a checkpointed run file, continued
    figures = pnm_petsc.plot(result)             # {"pattern", "displacement", "pressure"}
    with pnm_petsc.Simulation(cfg) as sim:       # step by step
        P = [state.P_inj for state in sim.steps()]

Importing the package has no side effects and imports neither PETSc nor MPI: the names
above are loaded on first use (PEP 562), and PETSc is initialised by the first call that
needs it (``run``, ``Simulation``) unless the caller has initialised it already. The
command line is ``python -m pnm_petsc`` (:mod:`pnm_petsc.cli`).
"""

from .model.version import __version__

#: Public name -> the module that defines it (imported when the name is first used).
_LAZY = {
    "Config": ".model.config",
    "ConfigError": ".model.config",
    "case_names": ".model.config",
    "ConvergenceError": ".model.errors",
    "PhysicsError": ".model.errors",
    "RunFile": ".post.reader",
    "plot": ".post.plotting",
    "compare": ".post.plotting",
    "run": ".api",
    "resume": ".api",
    "Simulation": ".api",
    "State": ".api",
    "Result": ".api",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name):
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(_LAZY[name], __name__), name)
    globals()[name] = value  # later look-ups do not come here
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
