"""Independent references the tests compare the solvers with (serial, plain Python).

The heap-based invasion percolation lives in :mod:`pnm_petsc.verify.ipref`.
"""

import h5py
import numpy as np

# The invasion-percolation reference is shared with the verification report.
from pnm_petsc.verify.ipref import DIRS, invasion_percolation, throat_radius

__all__ = ["DIRS", "VOLATILE", "floating_row_force", "invasion_percolation", "net_fluxes",
           "run_sim", "runfile_contents", "runfile_diff", "solid", "throat_radius"]

#: What depends on the wall clock, the machine or the command line, not on the run.
VOLATILE = ("provenance", "wall_s", "wall_before", "write_s", "rss_max_mb")


def runfile_contents(path, skip=VOLATILE):
    """Every dataset, its storage and its attributes in a run file (``name``,
    ``name#storage``: chunks and filters, ``name@attr``), but those whose name contains a
    word of ``skip``."""
    out = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            out[name] = obj[...]
            out[f"{name}#storage"] = np.array(repr((obj.chunks, obj.compression,
                                                    obj.compression_opts, obj.shuffle)))
        for k, v in obj.attrs.items():
            out[f"{name}@{k}"] = v

    with h5py.File(path, "r") as f:
        f.visititems(visit)
    return {k: v for k, v in out.items() if not any(w in k for w in skip)}


def runfile_diff(a, b, skip=VOLATILE):
    """The names whose values differ between run files ``a`` and ``b`` (or that only one
    has), compared exactly (``nan`` equal to ``nan``): ``[]`` for the same run."""
    da, db = runfile_contents(a, skip), runfile_contents(b, skip)
    bad = sorted(set(da) ^ set(db))
    for k in sorted(set(da) & set(db)):
        x, y = np.asarray(da[k]), np.asarray(db[k])
        same = x.shape == y.shape and x.dtype == y.dtype and (
            np.array_equal(x, y, equal_nan=True) if x.dtype.kind in "fc"
            else np.array_equal(x, y))
        if not same:
            bad.append(k)
    return bad


def run_sim(**kw):
    """A 16 x 16 run (one pore a step, MODEL.md section 8 literally, unless ``kw`` says
    otherwise) to its stop rule: ``(simulation, summary, series as arrays)``."""
    from petsc4py import PETSc

    from pnm_petsc.model.config import Config
    from pnm_petsc.solver.simulation import Simulation

    base = dict(Nx=16, Ny=16, lam=0.3, seed=2, fill_tol=0.0)
    base.update(kw)
    sim = Simulation(Config.from_dict(base), PETSc.COMM_WORLD)
    summary = sim.run()
    return sim, summary, {k: np.asarray(v) for k, v in sim.record.series.items()}


def stepped_and_restored(cfg, steps, path):
    """A simulation stepped ``steps`` steps, checkpointed through the run file's writer into
    ``path``, and a fresh one restored from it: ``(a, its driver, b, b's driver)``."""
    from petsc4py import PETSc

    from pnm_petsc.running.output import RunWriter
    from pnm_petsc.solver.driver import RunDriver
    from pnm_petsc.solver.simulation import Simulation

    a = Simulation(cfg, PETSc.COMM_WORLD)
    driver = RunDriver(a)
    for _ in zip(range(steps), driver.steps(), strict=False):
        pass
    writer = RunWriter(str(path), a)
    writer.checkpoint(driver)
    writer.abandon(remove=True)
    b = Simulation(cfg, PETSc.COMM_WORLD)
    restored = RunDriver(b)
    restored.restore(str(path))
    return a, driver, b, restored


def solid(lat, cfg):
    """The solid's solver on its problem (MODEL.md section 6), for tests of the solid alone."""
    from pnm_petsc.solver.solid_problem import SolidProblem
    from pnm_petsc.solver.solid_solver import SolidSolver

    return SolidSolver(SolidProblem(lat, cfg), cfg)


def net_fluxes(cfg, p, s, invaded, trapped, r_nodes, active=None):
    """Net outflow of every pore by the flux laws of MODEL.md section 3, pore by pore."""
    Nx, Ny = cfg.Nx, cfg.Ny
    net = np.zeros((Nx, Ny))
    l = 2 * cfg.a
    for i in range(Nx):
        for j in range(Ny):
            for d, (di, dj) in enumerate(DIRS):
                r = throat_radius(r_nodes, i, j, d)
                ni, nj = i + di, j + dj
                outside = not (0 <= ni < Nx and 0 <= nj < Ny)
                sj = s[i, j] if outside else s[ni, nj]
                mu = 0.5 * (s[i, j] + sj) * cfg.mu_in + (1 - 0.5 * (s[i, j] + sj)) * cfg.mu_def
                g = np.pi * r**4 / (8 * mu * l) if mu > 0 else np.inf
                if outside:
                    if not trapped[i, j]:
                        net[i, j] += g * p[i, j]
                    continue
                if trapped[i, j] or trapped[ni, nj]:
                    continue
                pc = 2 * cfg.sigma * np.cos(cfg.theta) / r
                if invaded[i, j] and not invaded[ni, nj]:
                    net[i, j] += g * max(0.0, p[i, j] - p[ni, nj] - pc)
                elif invaded[ni, nj] and not invaded[i, j]:
                    net[i, j] -= g * max(0.0, p[ni, nj] - p[i, j] - pc)
                elif np.isfinite(g):
                    net[i, j] += g * (p[i, j] - p[ni, nj])
    return net


def floating_row_force(lat, F0, seed):
    """Node forces ``(2, nnx, nny)`` on this rank's nodes of an 8 x 4 lattice: row j = 2
    pulled apart hard at both ends (50 F0), random pushes (up to 3 F0) inside, so that
    segments of nodes no contact holds appear during Newton (the energy line search's case).
    """
    rng = np.random.default_rng(seed)
    G = np.zeros((2, lat.Nx + 1, lat.Ny + 1))
    G[0, 1, 2], G[0, 7, 2] = -50.0 * F0, 50.0 * F0
    G[0, 2:7, 2] = rng.uniform(-3.0, 3.0, 5) * F0
    G[1, 1:8, 1:3] = rng.uniform(-3.0, 3.0, (7, 2)) * F0
    return G[:, lat.NI, lat.NJ]
