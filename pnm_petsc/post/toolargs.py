"""Argument parsing shared by the post-processing commands (plot, compare, regimes, xdmf,
aggregate): a bad command line becomes one ``error:`` line and status 2, never argparse's
``SystemExit`` in the middle of a caller."""

import argparse
import sys


class UsageError(ValueError):
    """A bad command line; the message starts with the command's name."""


class HelpShown(Exception):
    """``--help`` was printed; ``code`` is the exit status."""

    def __init__(self, code):
        super().__init__(code)
        self.code = code


class ToolParser(argparse.ArgumentParser):
    """argparse that raises :class:`UsageError` / :class:`HelpShown` instead of exiting."""

    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")

    def exit(self, status=0, message=None):
        if message:
            print(message, file=sys.stderr, end="")
        raise HelpShown(status or 0)
