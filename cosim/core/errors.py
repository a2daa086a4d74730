"""Exception hierarchy of the cosim package."""

__all__ = ["CosimError", "ParameterError", "DesignError", "CertificationError"]


class CosimError(Exception):
    """Base class of every error raised on purpose by :mod:`cosim`."""


class ParameterError(CosimError, ValueError):
    """A model or design parameter is out of range or of the wrong shape."""


class DesignError(CosimError, RuntimeError):
    """An LMI design did not return an optimal, certified solution."""


class CertificationError(CosimError, RuntimeError):
    """A gain set failed an independent check (poles, H-infinity norm, sampling)."""
