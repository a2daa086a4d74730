"""The FMU side: the slave base class, the state format, building and the C binary."""

from ..core.lazy import lazy_attributes

# submodules load on first use (the FMU shells reach them as attributes)
__getattr__, __dir__ = lazy_attributes(__name__)
