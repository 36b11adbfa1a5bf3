"""Post-processing: reading run files and everything made from them.

What lives here: :mod:`~pnm_petsc.post.reader` (``RunFile``, the read-only, lazy reader
of run files), :mod:`~pnm_petsc.post.info` (``python -m pnm_petsc info``),
:mod:`~pnm_petsc.post.xdmf` (ParaView files), :mod:`~pnm_petsc.post.aggregate` (study
statistics) with :mod:`~pnm_petsc.post.disorder` (ensemble curves, bursts, finite-size
scaling: :mod:`~pnm_petsc.post.ensemble`, :mod:`~pnm_petsc.post.powerlaw`),
:mod:`~pnm_petsc.post.cluster` (cluster measures the run summary uses too),
:mod:`~pnm_petsc.post.patterns` (the pattern indicators and classifier),
the figures (:mod:`~pnm_petsc.post.plotting` and its ``plotting_*`` parts) and
:mod:`~pnm_petsc.post.toolargs` (the tools' shared argument parser).

May import: :mod:`pnm_petsc.model`, numpy, scipy, h5py, matplotlib (figures only). No PETSc and
no MPI: these run on one process, on a laptop, on any run file.
"""
