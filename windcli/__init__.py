"""windcli: small-UAV flight logs to wind measurements."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("windcli")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

from windcli.flight import Flight, FlightMeta, Stream  # noqa: E402

__all__ = ["Flight", "FlightMeta", "Stream", "__version__"]
