"""``python -m exohil``: the command line, as ``exohil``."""
import sys

from exohil.tools.cli.main import console

console()
