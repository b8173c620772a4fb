"""pybullet, imported without its banner.

`import pybullet` prints "pybullet build time: ..." from C (on stderr with pybullet 3.2.7, on
stdout with some builds), on the process's file descriptors, where Python's own redirection cannot
reach it. studio/__init__.py imports it through here once, so every later `import pybullet` in the
package (and in the eval workers, which import the package) gets the module without the banner.
"""

from __future__ import annotations

import ctypes
import os
import sys
from types import ModuleType


def import_pybullet() -> ModuleType:
    """pybullet, with fds 1 and 2 pointed at /dev/null while it loads."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
        saved = [os.dup(1), os.dup(2)]
    except OSError:  # no usable stdout or stderr: nothing to keep clean
        import pybullet

        return pybullet
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        import pybullet

        ctypes.CDLL(None).fflush(None)  # C's buffered banner goes to /dev/null, not later to fd 1
    finally:
        for fd, copy in zip((1, 2), saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
    return pybullet


pb = import_pybullet()
