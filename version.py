"""The package's version, recorded in every table and checkpoint stepmap writes (no dependencies,
so that any module may import it without importing the package's front door)."""

__version__ = "0.1.0"
