"""Where the package data lives: installed inside fsi_cli, or at the top of a checkout."""

from __future__ import annotations

import os
import sys
from importlib import resources
from pathlib import Path

_CHECKOUT = Path(__file__).resolve().parent.parent


def _folder(name: str) -> Path:
    installed = Path(str(resources.files("fsi_cli"))) / name
    if installed.is_dir() and any(installed.iterdir()):
        return installed
    return _CHECKOUT / name


def templates_dir() -> Path:
    return _folder("templates")


def cases_dir() -> Path:
    return _folder("cases")


def default_case_path() -> Path:
    return cases_dir() / "tall_building.toml"


# fsi's own FreeFEM plugins (fsi_cli/plugins/): ./dev.sh builds them into the installation;
# FSI_PLUGIN_DIR names another folder (empty: none). freefem.py checks the folder before any
# script loads from it.
FSI_MUMPS = "fsi_mumps"
FSI_PLUGIN_DIR = "FSI_PLUGIN_DIR"


def fsi_plugin_dir() -> str:
    """Where fsi's own plugins are: FSI_PLUGIN_DIR if set (empty: nowhere), else the folder of
    this installation ./dev.sh builds them into (its prefix, the virtual environment)."""
    explicit = os.environ.get(FSI_PLUGIN_DIR)
    if explicit is not None:
        return explicit
    return os.path.join(sys.prefix, "lib", "fsi", "plugins")


def fsi_mumps_built() -> bool:
    """Whether fsi's MUMPS plugin is there (not whether it may be loaded: freefem.fsi_mumps checks)."""
    folder = fsi_plugin_dir()
    return bool(folder) and os.path.isfile(os.path.join(folder, f"{FSI_MUMPS}.so"))
