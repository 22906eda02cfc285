"""The interaction-torque sensor as a node on the bus (pure; ``send`` is injected): CiA 301 NMT
(boot-up → pre-operational; start → operational; stop; reset → boot-up again), a heartbeat
of ``[torque_sensor] heartbeat_period_s``, and a fixed TPDO1 answering every SYNC while
operational (transmission type 1): both joints' readings, a status byte (bit 0: saturated)
and a rolling counter. Its measurement model is ``plant/torque_sensor.py``; it takes no SDO
configuration (its mapping is fixed, as many simple CANopen sensors' are).
"""
from __future__ import annotations

from exohil.dbc.cia402 import SENSOR_NODE_ID, SENSOR_SATURATED, NmtCommand, NmtState


class SensorNode:
    def __init__(self, sensor, codec, send):
        self.sensor, self.codec, self.send = sensor, codec, send
        self.nmt = NmtState.PRE_OPERATIONAL
        self.counter = 0
        self.samples_sent = 0
        self.dropouts = 0

    def boot_up(self) -> None:
        self.nmt = NmtState.PRE_OPERATIONAL
        self.send(self.codec.encode("HB_Sensor", {"NmtState_Sensor": int(NmtState.BOOT_UP)}))

    def heartbeat(self) -> None:
        self.send(self.codec.encode("HB_Sensor", {"NmtState_Sensor": int(self.nmt)}))

    def nmt_command(self, command: int, node_id: int) -> None:
        if node_id not in (0, SENSOR_NODE_ID):
            return
        if command == NmtCommand.START:
            self.nmt = NmtState.OPERATIONAL
        elif command == NmtCommand.STOP:
            self.nmt = NmtState.STOPPED
        elif command == NmtCommand.ENTER_PRE_OPERATIONAL:
            self.nmt = NmtState.PRE_OPERATIONAL
        elif command in (NmtCommand.RESET_NODE, NmtCommand.RESET_COMMUNICATION):
            self.boot_up()

    def on_sync(self, k: int, t_s: float, saturate: bool = False) -> None:
        """Sample and send TPDO1_Sensor for period ``k`` (``k < 0``: the leg not released yet,
        nothing measured; ``saturate``: an injected fault, the reading reported saturated)."""
        if self.nmt != NmtState.OPERATIONAL or k < 0:
            return
        sample = self.sensor.sample(k, t_s)
        if sample is None:
            self.dropouts += 1
            return
        self.counter = (self.counter + 1) % 256
        self.samples_sent += 1
        status = SENSOR_SATURATED if sample.saturated or saturate else 0
        self.send(self.codec.encode("TPDO1_Sensor", {
            "InteractionTorqueHip": sample.hip_nm, "InteractionTorqueKnee": sample.knee_nm,
            "SensorStatus": status, "SensorCounter": self.counter}))

    def report(self) -> dict:
        return {"samples_sent": self.samples_sent, "dropouts": self.dropouts, "nmt": int(self.nmt)}
