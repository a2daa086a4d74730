"""The FMU side: the slave base class, the state format, building and the C binary."""


def __getattr__(name):
    """Submodules load on first use (the FMU shells reach them as attributes)."""
    import importlib
    try:
        return importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":
            raise
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
