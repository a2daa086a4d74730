"""The numpy core, bundled into the FMUs: parameters, model, plant steps, control law,
ground signals."""


def __getattr__(name):
    """Submodules load on first use (the FMU shells reach them as attributes)."""
    import importlib
    try:
        return importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":
            raise
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
