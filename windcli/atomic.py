"""Atomic output: a reader (or a crash) never sees a half-written file or folder.

Files (:func:`atomic_write`) are written to a temporary sibling and renamed over the target.
Folders (:func:`publish_dir`, used by :meth:`windcli.flight.Flight.write`) are built in a
temporary sibling ``.NAME.<pid>.<random>.tmp`` and then moved in one step:

* a new output is moved with *rename without replace* (Linux ``renameat2(RENAME_NOREPLACE)``),
  so of two runs writing the same output at once exactly one wins; the other gets
  :class:`OutputExists`;
* an output replaced with ``--force`` is *swapped* with the new folder in one step (Linux
  ``renameat2(RENAME_EXCHANGE)``): the path always holds either the old or the new flight,
  never nothing. The old one, now at the temporary name, is then removed.

Where ``renameat2`` is missing (not Linux, glibc < 2.28, a file system refusing the flags)
the fallback is: for a new output, ``mkdir`` of the target as an exclusive claim and a
rename over that empty folder (on Windows a plain rename, which never replaces); for a
replacement, two renames (old -> ``.NAME.<pid>.old``, new -> NAME), where a kill between the
two leaves only ``.NAME.<pid>.old``: the next write puts it back (:func:`clean_stale`).

Temporary names carry the writer's pid, so the next write to the same output can tell the
leftovers of a killed run (pid no longer running) from a write in progress and remove them.

A symlinked output folder is followed (``Flight.write`` replaces the folder it points to and
keeps the link). Errors of the file system (permission denied, read-only, disk full) are
:class:`OutputError` from ``Flight.write``: user errors (exit code 2), which
:func:`check_writable` finds before the work starts.
"""

from __future__ import annotations

import ctypes
import errno
import functools
import logging
import os
import re
import shutil
import tempfile
from pathlib import Path

from windcli.errors import WindcliError

log = logging.getLogger(__name__)

_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


class OutputError(WindcliError):
    """An output that cannot be written (permission, read-only, disk full, not a folder)."""

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class OutputExists(OutputError):
    """The output exists (or another run created it meanwhile) and is not to be replaced."""

    def __init__(self, path: str | os.PathLike):
        super().__init__(path, "exists; use --force to replace it")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def publish_mode(path: str | os.PathLike, is_dir: bool = False) -> None:
    """Give a temporary file or folder the permissions a plain ``open``/``mkdir`` would.

    ``mkstemp``/``mkdtemp`` create them private (0600/0700); the published output should
    be readable as any other file the user writes.
    """
    os.chmod(path, (0o777 if is_dir else 0o666) & ~_umask())


def output_error(path: str | os.PathLike, exc: OSError) -> OutputError:
    """``exc`` (raised writing ``path``) as the one-line user error."""
    where = (
        f" ({exc.filename})" if exc.filename and os.fspath(exc.filename) != os.fspath(path) else ""
    )
    return OutputError(path, f"cannot be written: {exc.strerror or exc}{where}")


def check_writable(path: str | os.PathLike) -> None:
    """Raise :class:`OutputError` unless ``path`` (a file or folder to create or replace)
    can be written: call it before long work, so it fails at once.

    The nearest existing folder above ``path`` (``mkdir -p`` creates the rest) must take a
    new file: tried with a probe file, which permission bits alone cannot tell (root,
    ACLs, read-only mounts). A symlink is checked where it points.
    """
    p = Path(os.path.realpath(path))
    parent = p.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(path, f"cannot be written: {parent} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=_tmp_prefix(p), suffix=".tmp", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputError(path, f"cannot be written: {e.strerror or e} ({parent})") from None


def atomic_write(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary sibling file and a rename.

    The temporary file is complete and flushed before :func:`os.replace` swaps it in, which
    is atomic on POSIX and Windows. ``str`` data is written as UTF-8 with ``\\n`` line ends.
    File-system errors propagate as the ``OSError`` they are: call :func:`check_writable`
    before the work that produces ``data``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(path), suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        publish_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def make_tmp_dir(final: Path) -> Path:
    """A new temporary folder beside ``final`` (same file system: the renames are atomic)."""
    tmp = Path(tempfile.mkdtemp(prefix=_tmp_prefix(final), suffix=".tmp", dir=final.parent))
    publish_mode(tmp, is_dir=True)
    return tmp


def publish_dir(tmp: Path, final: Path, replace: bool) -> None:
    """Move the complete folder ``tmp`` to ``final`` in one step (see the module docstring).

    Without ``replace``, an existing ``final`` (even one created meanwhile by another run)
    raises :class:`OutputExists` and ``tmp`` is left to the caller. With ``replace``, an
    existing ``final`` is swapped with ``tmp`` and removed.
    """
    if replace and os.path.lexists(final):
        _exchange(tmp, final)
        shutil.rmtree(tmp, ignore_errors=True)  # the old folder, now at the temporary name
        return
    try:
        _rename_noreplace(tmp, final)
    except FileExistsError:
        if not replace:
            raise OutputExists(final) from None
        _exchange(tmp, final)  # created meanwhile by another run: the last one wins
        shutil.rmtree(tmp, ignore_errors=True)


def clean_stale(final: Path) -> list[str]:
    """Remove what killed writes of ``final`` left beside it; returns what was done.

    Only ``.NAME.<pid>.*.tmp`` and ``.NAME.<pid>.old`` entries whose pid no longer runs on
    this machine are touched (a write in progress keeps its own). A ``.old`` folder is put
    back as ``final`` when ``final`` is missing (a replacement killed between its two
    renames), else removed. Each action is also logged as a warning.
    """
    pattern = re.compile(rf"\.{re.escape(final.name)}\.(\d+)\.(?:[^/]*\.tmp|old)")
    done = []
    try:
        entries = list(final.parent.iterdir())
    except OSError:
        return done
    for p in sorted(entries):
        m = pattern.fullmatch(p.name)
        if not m or _pid_runs(int(m[1])):
            continue
        try:
            if p.name.endswith(".old") and not os.path.lexists(final):
                os.rename(p, final)
                done.append(f"restored {final} from {p.name}, left by a killed run")
                continue
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            done.append(f"removed {p}, left by a killed run (pid {m[1]})")
        except OSError as e:
            done.append(f"could not remove {p}, left by a killed run: {e.strerror or e}")
    for line in done:
        log.warning("windcli: warning: %s", line)
    return done


# ------------------------------------------------------------------ internals
def _tmp_prefix(final: Path) -> str:
    return f".{final.name}.{os.getpid()}."


def _pid_runs(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError):
        return True  # another user's process, or cannot tell: not clearly stale
    return True


def _renameat2(src: Path, dst: Path, flags: int) -> bool:
    """``renameat2(src, dst, flags)``; False when the system or file system lacks it."""
    fn = getattr(_libc(), "renameat2", None)
    if fn is None:
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), os.fspath(dst))


@functools.cache
def _libc():
    try:
        return ctypes.CDLL(None, use_errno=True)
    except (OSError, TypeError):  # no C library to load (Windows)
        return None


def _rename_noreplace(src: Path, dst: Path) -> None:
    """Rename, raising FileExistsError when ``dst`` exists, even if created meanwhile."""
    if _renameat2(src, dst, _RENAME_NOREPLACE):
        return
    if os.name == "nt":
        os.rename(src, dst)  # never replaces on Windows
        return
    os.mkdir(dst)  # the exclusive claim (FileExistsError if taken) ...
    os.rename(src, dst)  # ... replaced by the folder: POSIX renames over an empty one


def _exchange(src: Path, dst: Path) -> None:
    """Swap ``src`` and ``dst`` (dst is never missing), else the two-rename fallback."""
    if _renameat2(src, dst, _RENAME_EXCHANGE):
        return
    old = dst.with_name(f".{dst.name}.{os.getpid()}.old")
    os.rename(dst, old)
    os.rename(src, dst)
    os.rename(old, src)  # the caller removes src: the old folder
