"""liverstudy: organ-scale liver regrowth after partial resection, as a parameter study."""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("liverstudy")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
