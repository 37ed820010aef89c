"""windcli's user cache folder: files it can remake, kept between runs and reinstalls.

``$WINDCLI_CACHE`` if set, else ``$XDG_CACHE_HOME/windcli``, else ``~/.cache/windcli``
(the XDG base-directory convention; macOS and Windows users get the same path under their
home, which is where their tools look too). Nothing in it is needed: deleting it costs the
time to remake what it held.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir(*parts: str) -> Path:
    """The cache folder (or a sub-folder of it), not created."""
    root = os.environ.get("WINDCLI_CACHE")
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = os.path.join(base, "windcli")
    return Path(root, *parts)
