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


class ReaderBug(WindcliError):
    """A reader failed in a way it did not foresee: a bug to report, shown as one line.

    Not a :class:`LogError` on purpose: the corruption tests accept a LogError for damaged
    bytes but must fail when a reader breaks unexpectedly.
    """

    def __init__(self, path: str | os.PathLike, fmt: str, exc: BaseException):
        self.path = os.fspath(path)
        super().__init__(
            f"{self.path}: could not be read as {fmt} ({type(exc).__name__}: {exc}); this is a "
            "windcli bug, please report it with the file"
        )
