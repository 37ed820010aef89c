"""The errors windcli reports to users as one line (``windcli: error: FILE: problem``)."""

from __future__ import annotations

import os


class WindcliError(Exception):
    """An error the user can act on; the CLI prints it as one line and exits with code 2."""


class LogError(WindcliError):
    """A log (or truth) file that cannot be read.

    Parameters
    ----------
    path
        The file at fault.
    problem
        What is wrong with it, and what to do where that is not obvious.
    """

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")
