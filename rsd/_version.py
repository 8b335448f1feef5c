"""The package version (a leaf module, so that the run-folder writers can stamp it without importing rsd)."""

__version__ = "0.1.0"
