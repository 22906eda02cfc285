"""JUnit XML reports (the layout CI systems read: one testsuite, a testcase per check or row,
``failure``/``error`` elements), written with the standard library's ElementTree."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from exohil.tools.rig.errors import UserError


@dataclass(frozen=True)
class Case:
    classname: str
    name: str
    time_s: float = 0.0
    failure: str | None = None        # why it failed
    error: str | None = None          # why it could not be evaluated
    details: str = ""                 # system-out


def write_junit(path: str | Path, suite: str, cases: list[Case]) -> None:
    root = ET.Element("testsuite", name=suite, tests=str(len(cases)),
                      failures=str(sum(c.failure is not None for c in cases)),
                      errors=str(sum(c.error is not None for c in cases)),
                      time=f"{sum(c.time_s for c in cases):.2f}")
    for c in cases:
        case = ET.SubElement(root, "testcase", classname=c.classname, name=c.name, time=f"{c.time_s:.2f}")
        if c.error is not None:
            ET.SubElement(case, "error", message=c.error).text = c.details
        elif c.failure is not None:
            ET.SubElement(case, "failure", message=c.failure).text = c.details
        if c.details:
            ET.SubElement(case, "system-out").text = c.details
    try:
        ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    except OSError as err:
        raise UserError(f"--junit {path}: cannot write: {err.strerror}") from None
