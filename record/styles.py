"""The series' names and colours, without rerun-sdk: a node that records through a writer
process names its series without importing it."""
from __future__ import annotations


#: series name and colour by the last part of an entity path
STYLE = {
    "reference": ("reference", 0x9E9E9EFF), "measured": ("measured", 0x1E88E5FF), "true": ("true (plant)", 0x43A047FF),
    "estimated": ("estimated (observer)", 0xFB8C00FF), "commanded": ("commanded", 0x8E24AAFF),
    "saturated": ("sent (limited)", 0x1E88E5FF), "applied": ("applied (drive)", 0x43A047FF),
    "human": ("human torque (true)", 0x43A047FF), "eso_estimate": ("ESO estimate, −M̂·d̂", 0xFB8C00FF),
}


def apply_styles(rec, paths) -> None:
    """Name and colour every series whose last path part has a style."""
    for path in paths:
        style = STYLE.get(path.rsplit("/", 1)[-1])
        if style:
            rec.style(path, *style)

