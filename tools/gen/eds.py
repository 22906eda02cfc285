"""Generates ``dbc/drive.eds`` (``python -m exohil.tools.gen.eds``) from ``dbc/drive_objects.py`` and the
DBC's PDO layout, with ``canopen``'s EDS writer; a test regenerates it and fails when the
committed file differs."""
from __future__ import annotations

import sys

from exohil.bus.codec import load_database
from exohil.bus.eds import eds_path, load_od, render


def main() -> int:
    path = eds_path()
    path.write_text(render(load_database()))
    load_od(1)                     # canopen reads it back
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
