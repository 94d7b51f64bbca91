"""The version fsi writes into its files, apart from the package so that a module of any layer may name
it (the package itself hands out the API, the top layer)."""

__version__ = "0.1.0"
