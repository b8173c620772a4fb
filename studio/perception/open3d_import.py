"""open3d, also where the system has no libusb.

open3d 0.20 links libusb-1.0.so.0 (for its sensor support) and fails to import without it, as on
a fresh Debian machine. The `libusb-package` wheel ships that library; loading it globally first
lets the dynamic linker resolve open3d's dependency by its soname, so no apt package is needed.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from types import ModuleType


def import_open3d() -> ModuleType:
    try:
        import open3d
    except ImportError as error:
        if "libusb" not in str(error):
            raise
        import libusb_package

        bundled = Path(libusb_package.__file__).parent / "libusb-1.0.so"
        ctypes.CDLL(str(bundled), mode=ctypes.RTLD_GLOBAL)
        import open3d
    return open3d


o3d = import_open3d()
