"""Running: from a configuration to a published run file, one run or a study.

What lives here: :mod:`~pnm_petsc.running.runner` (``execute``: one run on a
communicator), :mod:`~pnm_petsc.running.output` (the run file: snapshots, checkpoints,
atomic publication), :mod:`~pnm_petsc.running.control` (signals and periodic
checkpoints), :mod:`~pnm_petsc.running.provenance`, :mod:`~pnm_petsc.running.progress`
(progress lines and the summary table), :mod:`~pnm_petsc.running.study` (sweeps and
ensembles), :mod:`~pnm_petsc.running.farm` (the MPI task farm shared by studies and the
verification) and :mod:`~pnm_petsc.running.entry` (what every MPI entry point shares).

May import: :mod:`pnm_petsc.model`, :mod:`pnm_petsc.post`, :mod:`pnm_petsc.solver`.
"""
