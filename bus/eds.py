"""The emulated drive's EDS (CiA 306) from ``dbc/drive_objects.py``, through the ``canopen``
package: its object dictionary classes and its EDS writer and reader, no hand-written INI.
The PDO mapping defaults are taken from the DBC's PDO layout, so the EDS and the DBC agree by
construction (``tests/test_eds.py`` checks it both ways)."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import canopen
from canopen.objectdictionary import ODArray, ODRecord, ODVariable, ObjectDictionary
from canopen.objectdictionary.eds import export_eds

from exohil.dbc.drive_objects import PDOS, drive_objects

EDS_FILE = "drive.eds"
FILE_INFO = {"FileName": EDS_FILE, "FileVersion": 1, "FileRevision": 0, "EdsVersion": "4.0",
             "Description": "exohil emulated Kollmorgen-style CiA 402 drive (cyclic synchronous torque)",
             "CreationDate": "12-15-2026", "CreationTime": "12:00AM", "CreatedBy": "exohil tools/gen/eds.py",
             "ModificationDate": "12-15-2026", "ModificationTime": "12:00AM", "ModifiedBy": "exohil tools/gen/eds.py"}
DEVICE_INFO = {"vendor_name": "exohil (Kollmorgen-style)", "vendor_number": 0x6A, "product_name": "exohil drive",
               "product_number": 0, "revision_number": 1, "order_code": "", "simple_boot_up_master": False,
               "simple_boot_up_slave": True, "granularity": 8, "dynamic_channels_supported": False,
               "group_messaging": False, "nr_of_RXPDO": 1, "nr_of_TXPDO": 2, "LSS_supported": False,
               "allowed_baudrates": {125_000, 250_000, 500_000, 1_000_000}}


def pdo_layout(db, joint: str = "Hip") -> dict[str, list[tuple[str, int]]]:
    """The DBC's PDOs of one drive: message (no joint) -> [(signal (no joint), bits)] in frame order."""
    layout = {}
    for message in PDOS:
        m = db.get_message_by_name(f"{message}_{joint}")
        layout[message] = [(s.name.rsplit("_", 1)[0], s.length) for s in sorted(m.signals, key=lambda s: s.start)]
    return layout


def _variable(e, name=None) -> ODVariable:
    v = ODVariable(name or e.name, e.index, e.subindex)
    v.data_type, v.access_type, v.pdo_mappable, v.unit = e.data_type, e.access, e.pdo, e.unit
    if isinstance(e.default, str):
        v.default_raw = e.default
    else:
        v.default = e.default
        if e.default < 0:                 # canopen 2.3's EDS writer would write "0x-3", which it cannot read
            v.default_raw = str(e.default)
    v.min, v.max = e.low, e.high
    return v


def build_od(db) -> ObjectDictionary:
    """The drive's object dictionary as a ``canopen`` ObjectDictionary."""
    od = ObjectDictionary()
    for key, value in DEVICE_INFO.items():
        setattr(od.device_information, key, value)
    for obj in drive_objects(pdo_layout(db)):
        if obj.kind == "var":
            od.add_object(_variable(obj.entries[0]))
            continue
        container = (ODRecord if obj.kind == "record" else ODArray)(obj.name, obj.index)
        for e in obj.entries:
            container.add_member(_variable(e))
        od.add_object(container)
    return od


def render(db) -> str:
    """The EDS text (deterministic: fixed file dates)."""
    import io
    out = io.StringIO()
    export_eds(build_od(db), out, file_info=dict(FILE_INFO))
    return out.getvalue()


class SendOnlyBus:
    """The bus of a ``canopen`` Network that our own loop reads: only ``send`` goes through it;
    frames come in by ``Network.notify``."""

    def __init__(self, send):
        self.send = send


def od_entry(od, index: int, subindex: int = 0):
    """The dictionary entry of (index, subindex): its data type encodes and decodes values."""
    obj = od[index]
    return obj[subindex] if hasattr(obj, "subindices") else obj


def eds_path() -> Path:
    return Path(str(resources.files("exohil.dbc").joinpath(EDS_FILE)))


def load_od(node_id: int | None = None):
    """The committed EDS read by ``canopen`` (``$NODEID`` resolved when ``node_id`` is given)."""
    return canopen.import_od(str(eds_path()), node_id)
