"""fsi: steady fluid-structure interaction with a penalized fictitious domain.

The Python API (fsi_cli/api.py): load_case, run, resume, Result. It is imported on first use,
so that `fsi --version` and `fsi check` pay nothing for it. (The run's modules are the package
fsi_cli.runner, not fsi_cli.run, so that importing them never hides the API's run.)
"""

from .version import __version__

_API = ("load_case", "run", "resume", "Result")
__all__ = [*_API, "__version__"]


def __getattr__(name):
    if name in _API:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'fsi_cli' has no attribute {name!r}")


def __dir__():
    # the lazy names are not in the module's namespace until first used; dir() and a notebook's
    # completion list them all the same
    return sorted(set(globals()) | set(__all__))
