"""exohil: a hardware-in-the-loop rehearsal rig for the firmware of a lower-limb rehabilitation
exoskeleton. One import package: the repository's top-level folders (bus, dbc, design, firmware,
model, plant, record, tools) are its subpackages (``pyproject.toml``, ``package-dir``)."""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("exohil")
except PackageNotFoundError:          # run from a tree that is not installed
    __version__ = "0+unknown"
