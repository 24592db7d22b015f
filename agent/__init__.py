"""safenav: an onboard agent that makes PX4 flight obey operator rules written in STL."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("safenav")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+src"
