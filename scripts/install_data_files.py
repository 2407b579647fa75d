"""Link each package's ``data_files`` (as its setup.py declares them) into a prefix.

An editable pip install does not install ``data_files``; colcon does. This puts the same files
at the same places (``share/<pkg>/launch``, ``share/<pkg>/config``, the ament index, ...) in the
venv, as symbolic links to the sources, so that ``get_package_share_directory`` and
``ros2 launch`` find in the venv what they find in a colcon install.

    python scripts/install_data_files.py PREFIX SRC_DIR PKG...
"""

from __future__ import annotations

import os
import runpy
import sys
from pathlib import Path
from unittest import mock


def data_files(pkg_dir: Path) -> list[tuple[str, list[str]]]:
    """The ``data_files`` argument of the package's ``setup()`` (run in its folder)."""
    captured: dict = {}
    cwd = os.getcwd()
    os.chdir(pkg_dir)
    try:
        with mock.patch("setuptools.setup", lambda **kw: captured.update(kw)):
            runpy.run_path(str(pkg_dir / "setup.py"), run_name="__main__")
    finally:
        os.chdir(cwd)
    return [(dest, list(files)) for dest, files in captured.get("data_files", [])]


def install(prefix: Path, pkg_dir: Path) -> list[Path]:
    made = []
    for dest, files in data_files(pkg_dir):
        for f in files:
            src = (pkg_dir / f).resolve()
            target = prefix / dest / src.name
            target.parent.mkdir(parents=True, exist_ok=True)
            if target.is_symlink() or target.exists():
                target.unlink()
            target.symlink_to(src)
            made.append(target)
    return made


def main(argv: list[str]) -> int:
    prefix, src, *pkgs = argv
    for p in pkgs:
        install(Path(prefix), Path(src) / p)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
