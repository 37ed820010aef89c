"""Placeholder: being written."""

from windcli.errors import LogError

NAME = "tlog"
DESCRIPTION = "(not yet implemented)"


def detect(path, head):
    return 0


def read(path, *, progress=None, **options):
    raise LogError(path, "reader not implemented yet")
