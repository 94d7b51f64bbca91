"""fsi: steady fluid-structure interaction with a penalized fictitious domain."""

__version__ = "0.1.0"
