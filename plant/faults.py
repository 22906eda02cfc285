"""Encoder and drive faults of the scenario's ``[fault]`` (pure; ``model/fault_params.py``),
acted on in the plant: ``encoder_freeze`` (the joint's position stays at its value of
``at_cycle``), ``encoder_jump`` (it is offset by ``jump_deg`` from ``at_cycle`` on, as a slipped
encoder), ``drive_emcy`` (the drive faults with ``emcy_code`` and sends the EMCY: 0x2310
over-current, 0x8611 following error), ``drive_fault`` (the drive faults with no EMCY on the
bus), ``sensor_saturated`` (the torque sensor reports every reading saturated). Frame faults
on the drives' and the sensor's frames are ``bus/frame_faults.py``'s.
"""
from __future__ import annotations

from exohil.model.fault_params import FaultParams, HitLog


class PlantFaults:
    def __init__(self, params: FaultParams):
        self.p = params
        self.log = HitLog()
        self.frozen: int | None = None
        self.fired = False

    def encoder(self, joint: str, counts: int, k: int, counts_per_deg: float) -> int:
        """The position (counts) the joint's drive reports in cycle ``k``."""
        p = self.p
        if joint != p.joint or p.kind not in ("encoder_freeze", "encoder_jump") or not p.active(k):
            return counts
        self.log.hit(k)
        if p.kind == "encoder_jump":
            return counts + round(p.jump_deg * counts_per_deg)
        if self.frozen is None:
            self.frozen = counts
        return self.frozen

    def drive_fault(self, k: int) -> tuple[str, int, bool] | None:
        """(joint, code, send the EMCY) once, at ``at_cycle``, for the drive faults."""
        p = self.p
        if p.kind not in ("drive_emcy", "drive_fault") or self.fired or not p.active(k):
            return None
        self.fired = True
        self.log.hit(k)
        return p.joint, p.emcy_code, p.kind == "drive_emcy"

    def sensor_saturated(self, k: int) -> bool:
        """The torque sensor reports its readings saturated in cycle ``k``."""
        if self.p.kind != "sensor_saturated" or not self.p.active(k):
            return False
        self.log.hit(k)
        return True
