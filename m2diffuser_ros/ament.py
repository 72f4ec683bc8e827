"""Resolve package resources and executables the way ``ros2 run`` / ``ros2 pkg prefix`` do.

``ros2 run PKG EXE`` looks PKG up in the ament resource index on AMENT_PREFIX_PATH and runs
``<prefix>/lib/PKG/EXE``. This module does the same without the ros2 CLI, which is not
installable from the package index.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE = "m2diffuser_ros"


def package_prefix(package: str = PACKAGE) -> Path:
    """Install prefix of a package registered in the ament index (raises LookupError)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return Path(get_package_prefix(package))
    except PackageNotFoundError as exc:
        path = os.environ.get("AMENT_PREFIX_PATH", "")
        raise LookupError(f"package {package!r} not found in the ament index (AMENT_PREFIX_PATH={path!r})") from exc


def package_share(package: str = PACKAGE) -> Path:
    """``share/<package>`` of an installed package."""
    return package_prefix(package) / "share" / package


def find_executable(executable: str, package: str = PACKAGE) -> Path:
    """Path of ``ros2 run package executable``: ``<prefix>/lib/<package>/<executable>``."""
    exe = package_prefix(package) / "lib" / package / executable
    if not (exe.is_file() and os.access(exe, os.X_OK)):
        raise LookupError(f"no executable {executable!r} in {exe.parent}")
    return exe
