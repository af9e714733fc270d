"""The package version (one place: the root package, the trial keys and the live store read it)."""

__version__ = "0.13.2"
