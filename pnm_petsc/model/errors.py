"""Errors the simulator raises, each carrying what a user needs to act on it, and the exit
statuses of every command (defined here once)."""

#: Exit statuses of ``python -m pnm_petsc`` and its tools (README, "Exit status").
EXIT_OK, EXIT_BAD_INPUT, EXIT_RUN_FAILED, EXIT_CHECKPOINTED = 0, 2, 3, 4


class PnmError(RuntimeError):
    """Base class of the simulator's run-time errors.

    Parameters
    ----------
    *args
        The message: the evidence, as long as it needs to be.
    headline : str, optional
        One line a user can act on (what stopped, and the option to try), shown before
        the evidence; None: the message stands alone.
    """

    def __init__(self, *args, headline=None):
        super().__init__(*args)
        self.headline = headline


class ConvergenceError(PnmError):
    """A KSP, SNES or outer iteration did not converge.

    Parameters
    ----------
    solver : str
        Which solver (``"pressure KSP"``, ``"mechanics SNES"``, ``"active set"``, ...).
    reason : int or str
        PETSc converged reason (negative: diverged) or a description.
    iterations : int
        Iterations done.
    detail : str, optional
        Extra context (step, time, residual).
    """

    def __init__(self, solver, reason, iterations, detail=""):
        self.solver, self.reason, self.iterations, self.detail = (
            solver, reason, iterations, detail)
        msg = f"{solver} did not converge: reason {reason} after {iterations} iterations"
        super().__init__(msg + (f" ({detail})" if detail else ""))


class PhysicsError(PnmError):
    """The run reached a state the model does not cover (says what and where)."""
