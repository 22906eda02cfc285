"""Drive profiles (pure data): which objects of the dictionary (``dbc/drive_objects.py``) a drive
has, and the ranges it accepts where they are narrower than the EDS's. ``[drives] profile``
chooses one for the plant's two drives; the firmware has to cope with every one of them, since
a real drive may be any of them (``docs/bus.md``, "Drive profiles").

* ``exohil``: the full dictionary of ``dbc/drive.eds`` (what the rig's drives always had).
* ``minimal``: only what CiA 301 and CiA 402 make mandatory for a drive in cyclic synchronous
  torque mode with heartbeat: no 1006h, 1019h, 6007h, 605Ah, 608Fh (all optional); 6072h
  accepted up to 1000 ‰ only; 60C2h in whole milliseconds only.
* ``akd``: the Kollmorgen AKD's published object list (AKD CANopen manual, Edition H, and the
  object-dictionary appendix of its May 2014 German edition): no 1019h (not in the list); no
  6072h, 6076h (not found in the manual's pages: the strict reading is that they are absent);
  no 6007h, 605Ah, 608Fh (not documented for the AKD's CANopen interface; the AKD's own
  parameters FBUS.PARAM and FB1.PSCALE hold these settings); 60C2h in whole milliseconds only
  (the manual: "only multiples of 1 ms"; Kollmorgen's recommendation of 0.25–4 ms is a
  recommendation, not a refusal, so 10 ms is accepted).

Mandatory everywhere (CiA 301 / CiA 402): 1000h, 1001h, 1017h, 1018h, the PDO objects, 6040h,
6041h, 6060h, 6061h, 6064h, 6071h, 6077h, 6502h. 1016h (heartbeat consumer) is optional in
CiA 301 but every profile here has it (the AKD lists it).
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class DriveProfile:
    name: str
    description: str
    absent: frozenset[int] = frozenset()                         # object indices the drive does not have
    highest: dict = field(default_factory=dict)                  # (index, subindex) -> highest value accepted
    interpolation_whole_ms: bool = False                         # 60C2h: only whole milliseconds

    def has(self, index: int) -> bool:
        return index not in self.absent


PROFILES = {p.name: p for p in (
    DriveProfile("exohil", "every object of dbc/drive.eds"),
    DriveProfile("minimal", "CiA 301/402 mandatory objects for cyclic synchronous torque only",
                 absent=frozenset({0x1006, 0x1019, 0x6007, 0x605A, 0x608F}),
                 highest={(0x6072, 0): 1000}, interpolation_whole_ms=True),
    DriveProfile("akd", "the Kollmorgen AKD's published CANopen object list",
                 absent=frozenset({0x1019, 0x6007, 0x605A, 0x6072, 0x6076, 0x608F}),
                 interpolation_whole_ms=True),
)}
PROFILE_NAMES = tuple(PROFILES)
