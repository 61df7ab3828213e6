"""The version of stochtp, read where it is written: the installed distribution's metadata, or the
``pyproject.toml`` of a tree that is not installed."""

__all__ = ["version"]


def version() -> str:
    """The version of the installed distribution; in a tree that is not installed, the one of its
    ``pyproject.toml``. ``pyproject.toml`` is the one place the version is written."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("stochtp")
    except PackageNotFoundError:
        pass
    from pathlib import Path

    import tomllib

    try:
        project = tomllib.loads((Path(__file__).resolve().parent.parent / "pyproject.toml").read_text("utf-8"))
        if project["project"]["name"] == "stochtp":
            return str(project["project"]["version"])
    except (OSError, KeyError, TypeError, tomllib.TOMLDecodeError):
        pass
    return "0+unknown"
