"""The version of torchrl-mtc: the package's ``__version__`` and the one a run's provenance records."""

__version__ = "0.1.0"
