"""The host-ilc version, in one place (the package, the CLI, run metadata and the firmware's HELLO use it)."""

__version__ = "0.3.0"


def version_info() -> tuple[int, int, int]:
    """(major, minor, patch) of this host-ilc, as the firmware reports it in HELLO."""
    parts = (__version__.split(".") + ["0", "0"])[:3]
    return tuple(int(part) for part in parts)  # type: ignore[return-value]
