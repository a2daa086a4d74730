"""The numpy core, bundled into the FMUs: parameters, model, plant steps, control law,
ground signals."""

from .lazy import lazy_attributes

# submodules load on first use (the FMU shells reach them as attributes)
__getattr__, __dir__ = lazy_attributes(__name__)
