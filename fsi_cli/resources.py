"""Where the package data lives: installed inside fsi_cli, or at the top of a checkout."""

from __future__ import annotations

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
