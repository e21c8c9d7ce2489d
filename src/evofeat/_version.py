"""The version of evofeat, in one place: the package, the run records and the build read it here."""

__version__ = "0.1.0"
