"""Scenario files: one TOML loader that rejects unknown keys, wrong types and out-of-range values
with one-line errors, and returns frozen dataclasses (``docs/scenarios.md`` documents each key).

Error format: ``run.toml: [human] noise_std_nm: expected in [0, 20], got -1``.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from exohil.design.designs import DesignMissing
from exohil.firmware.registry import CONTROLLERS, uses_torque_sensor
from exohil.model.fields import ParamError, check_ranges, describe_range, param, shown
from exohil.model.fault_params import FaultParams
from exohil.model.leg_params import MISMATCH_PARAMETERS, LegParams
from exohil.model.reference import GaitParams, StepParams
from exohil.firmware.supervisor import SupervisorLimits
from exohil.plant.drive import DriveParams
from exohil.plant.human import HumanTorqueParams
from exohil.plant.leg import FrictionParams
from exohil.plant.mismatch import FACTOR_META, MismatchParams
from exohil.plant.sensors import ActuatorParams, SensorParams
from exohil.plant.torque_sensor import TorqueSensorParams
from exohil.plant.setup import StartPose

DEFAULT_SCENARIO = "default.toml"


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message is one line naming file, key and range."""


@dataclass(frozen=True)
class RunParams:
    ts_s: float = param(0.002, doc="control period Ts (s): the SYNC period; 0.002 is the Kollmorgen AKD's "
                                   "default interpolation period (60C2h), the paper uses 0.01 (paper_10ms.toml)",
                        lo=1e-4, hi=0.1)
    substeps: int = param(2, doc="RK4 substeps of the plant per control period (2 → 1 ms at Ts = 2 ms; "
                                 "10 at Ts = 10 ms)", lo=1, hi=1000)
    reference: str = param("gait", doc="reference trajectory: the normative gait or the Fig. 4 hip step",
                           choices=("gait", "step"))
    start_blend_s: float = param(1.0, doc="the firmware's reference starts at the measured pose and joins the "
                                          "planned one by a minimum-jerk blend of this length (s); 0 = off",
                                 lo=0, hi=10)
    cycles: int = param(0, doc="control periods to run; 0: the whole reference (the gait repeats, the step "
                               "holds, so a longer run is a soak)", lo=0, hi=100_000_000)

    def __post_init__(self):
        check_ranges(self)

    def periods(self, reference_duration_s: float) -> int:
        """Control periods of the run: ``cycles``, or the reference's length when 0."""
        return self.cycles or int(round(reference_duration_s / self.ts_s))


@dataclass(frozen=True)
class ControllerChoice:
    name: str = param("eso_mpc", doc="controller to run", choices=tuple(CONTROLLERS))
    #: controller name -> its whole parameter dataclass, set by a program (a tuning candidate, a study)
    params: dict = field(default_factory=dict)
    #: controller name -> the keys a scenario file's [controller.<name>] sets, over the design for the period
    given: dict = field(default_factory=dict)

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class Scenario:
    source: str
    run: RunParams = RunParams()
    gait: GaitParams = GaitParams()
    step: StepParams = StepParams()
    controller: ControllerChoice = ControllerChoice()
    leg: LegParams = LegParams()
    friction: FrictionParams = FrictionParams()
    human: HumanTorqueParams = HumanTorqueParams()
    mismatch: MismatchParams = MismatchParams()
    plant: StartPose = StartPose()
    sensors: SensorParams = SensorParams()
    torque_sensor: TorqueSensorParams = TorqueSensorParams()
    actuators: ActuatorParams = ActuatorParams()
    drives: DriveParams = DriveParams()
    supervisor: SupervisorLimits = SupervisorLimits()
    fault: FaultParams = FaultParams()

    def with_section(self, **changes) -> "Scenario":
        return dataclasses.replace(self, **changes)

    def params_for(self, name: str | None = None):
        """Controller ``name``'s parameters (default: the scenario's controller): those a program
        set whole, else its structure, its design for this scenario's Ts and drive timing
        (``design/designs.toml``) and the keys the scenario file gives. Raises
        :class:`ScenarioError` (one line) where the period has no design."""
        name = name or self.controller.name
        if name in self.controller.params:
            return self.controller.params[name]
        try:
            return CONTROLLERS[name].default_params(self.run.ts_s, self.drives.rpdo_apply,
                                                    self.controller.given.get(name))
        except DesignMissing as err:
            raise ScenarioError(f"{self.source}: {err}") from None

    def with_params(self, name: str, params) -> "Scenario":
        """The scenario running controller ``name`` with ``params`` set whole."""
        return self.with_section(controller=dataclasses.replace(self.controller, name=name,
                                                                params={**self.controller.params, name: params}))

    def with_sensor_for(self, name: str) -> "Scenario":
        """The scenario with a torque sensor on the bus (``[torque_sensor]`` as given, present)
        when controller ``name`` reads one; unchanged otherwise (``compare`` and ``sweep`` run
        such a controller on a scenario that has none)."""
        if self.torque_sensor.present or not uses_torque_sensor(CONTROLLERS[name].rule_params(self.run.ts_s)):
            return self
        return self.with_section(torque_sensor=dataclasses.replace(self.torque_sensor, present=True))

    def with_cycles(self, cycles: int) -> "Scenario":
        """The scenario run for ``cycles`` control periods (``--cycles``); a one-line error if < 1.
        A run longer than the scenario's reference extends it (a soak keeps walking): more gait
        cycles, or a longer step test holding the step's target."""
        if cycles < 1:
            raise ScenarioError(f"--cycles {cycles}: expected at least 1 control period")
        needed_s = cycles * self.run.ts_s
        try:
            s = self.with_section(run=dataclasses.replace(self.run, cycles=cycles))
            if self.run.reference == "gait" and needed_s > self.gait.period_s * self.gait.cycles:
                s = s.with_section(gait=dataclasses.replace(self.gait, cycles=math.ceil(needed_s / self.gait.period_s)))
            elif self.run.reference == "step" and needed_s > self.step.duration_s:
                s = s.with_section(step=dataclasses.replace(self.step, duration_s=needed_s))
        except (ScenarioError, ParamError) as err:
            raise ScenarioError(f"--cycles {cycles}: longer than the reference can be made ({err})") from None
        return s


#: plain sections: TOML table name -> parameter dataclass
SECTIONS: dict[str, type] = {
    "run": RunParams, "gait": GaitParams, "step": StepParams, "leg": LegParams,
    "friction": FrictionParams, "plant": StartPose, "human": HumanTorqueParams, "sensors": SensorParams,
    "torque_sensor": TorqueSensorParams, "actuators": ActuatorParams, "drives": DriveParams, "supervisor": SupervisorLimits,
    "fault": FaultParams,
}


def _type_name(t: type) -> str:
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}[t]


def _check_type(where: str, value: Any, expected: type) -> Any:
    ok = (isinstance(value, expected) and not (expected is not bool and isinstance(value, bool))) or \
         (expected is float and isinstance(value, int) and not isinstance(value, bool))
    if not ok:
        raise ScenarioError(f"{where}: expected {_type_name(expected)}, got {shown(value)}")
    return float(value) if expected is float else value


def _build(cls: type, table: Any, where: str, skip: tuple[str, ...] = (), defaults: dict | None = None):
    """Instance of ``cls`` from a TOML table, every key checked for name, type and range;
    keys not in the table take ``defaults``, then the field defaults."""
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: expected a table, got {shown(table)}")
    fields = {f.name: f for f in dataclasses.fields(cls) if "doc" in f.metadata}
    values = {}
    for key, value in table.items():
        if key in skip:
            continue
        if key not in fields:
            raise ScenarioError(f"{where} {shown(key, raw=True)}: unknown key; expected one of {', '.join(fields)}")
        f = fields[key]
        values[key] = _check_type(f"{where} {key}", value, type(f.default))
    try:
        return cls(**{**(defaults or {}), **values})
    except ParamError as err:
        meta = fields[err.key].metadata if err.key in fields else {}
        raise ScenarioError(f"{where} {err}" if not meta else
                            f"{where} {err.key}: expected {describe_range(meta)}, got {shown(table[err.key])}") from err
    except (ValueError, TypeError) as err:
        raise ScenarioError(f"{where} {err}") from err


def parse_scenario(data: dict, source: str) -> Scenario:
    """A :class:`Scenario` from parsed TOML ``data``; ``source`` names the file in errors."""
    known = set(SECTIONS) | {"controller", "mismatch"}
    for name in data:
        if name not in known and not isinstance(data[name], dict):
            raise ScenarioError(f"{source}: {shown(name, raw=True)}: unknown top-level key; every key belongs to a "
                                f"section, one of {', '.join(sorted(known))}")
        if name not in known:
            raise ScenarioError(f"{source}: [{shown(name, raw=True)}]: unknown section; expected one of {', '.join(sorted(known))}")
    parts: dict[str, Any] = {name: _build(cls, data[name], f"{source}: [{name}]")
                             for name, cls in SECTIONS.items() if name in data}
    if "mismatch" in data:
        table = data["mismatch"]
        base = _build(MismatchParams, table, f"{source}: [mismatch]", skip=("factors",))
        factors = {}
        ftable = table.get("factors", {}) if isinstance(table, dict) else {}
        if not isinstance(ftable, dict):
            raise ScenarioError(f"{source}: [mismatch] factors: expected a table, got {shown(ftable)}")
        for key, value in ftable.items():
            where = f"{source}: [mismatch.factors] {key}"
            if key not in MISMATCH_PARAMETERS:
                raise ScenarioError(f"{where}: unknown leg parameter; expected one of {', '.join(MISMATCH_PARAMETERS)}")
            factors[key] = _check_type(where, value, float)
            if not (factors[key] > FACTOR_META["lo"] and factors[key] <= FACTOR_META["hi"]):
                raise ScenarioError(f"{where}: expected {describe_range(FACTOR_META)}, got {shown(value)}")
        parts["mismatch"] = dataclasses.replace(base, factors=factors)
    if "controller" in data:
        table = data["controller"]
        base = _build(ControllerChoice, table, f"{source}: [controller]", skip=tuple(CONTROLLERS))
        given = {}
        for name in CONTROLLERS:
            if isinstance(table, dict) and name in table:
                # validated against the structure now; merged over the period's design when used
                _build(CONTROLLERS[name].params_cls, table[name], f"{source}: [controller.{name}]",
                       defaults=CONTROLLERS[name].defaults)
                given[name] = dict(table[name])
        parts["controller"] = dataclasses.replace(base, given=given)
    scenario = Scenario(source=source, **parts)
    check_consistent(scenario)
    return scenario


def check_consistent(s: Scenario) -> None:
    """Rules that span sections. CiA 301: a heartbeat consumer time (1016h) not longer than the
    producer's period (1017h) faults between two good heartbeats, both ways round. A controller
    that reads the torque sensor needs one on the bus."""
    name = s.controller.name
    if uses_torque_sensor(CONTROLLERS[name].rule_params(s.run.ts_s)) and not s.torque_sensor.present:
        raise ScenarioError(f"{s.source}: [controller] name = {name!r} reads the torque sensor: expected "
                            f"[torque_sensor] present = true")
    period, consumer = s.supervisor.heartbeat_period_s, s.drives.controller_timeout_s
    if not period < consumer:
        raise ScenarioError(f"{s.source}: [supervisor] heartbeat_period_s = {period:g}: expected less than "
                            f"[drives] controller_timeout_s = {consumer:g} (the drives' heartbeat consumer time)")
    period, consumer = s.drives.heartbeat_period_s, s.supervisor.drive_heartbeat_timeout_s
    if not period < consumer:
        raise ScenarioError(f"{s.source}: [supervisor] drive_heartbeat_timeout_s = {consumer:g}: expected more "
                            f"than [drives] heartbeat_period_s = {period:g} (the drives' heartbeat period)")


def default_scenario_text() -> str:
    """The packaged default scenario's TOML text."""
    return resources.files("exohil.model.scenarios").joinpath(DEFAULT_SCENARIO).read_text(encoding="utf-8")


def scenario_text(path: str | Path | None = None) -> str:
    """The text of a scenario file (``None``: the packaged default's), as it ran: what a run
    directory keeps as ``scenario.toml``."""
    return Path(path).read_text(encoding="utf-8") if path else default_scenario_text()


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load a scenario file (``None``: the default scenario shipped with the package)."""
    if path is None:
        text = default_scenario_text()
        source = DEFAULT_SCENARIO
    else:
        p = Path(path)
        source = p.name
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ScenarioError(f"{path}: no such scenario file") from None
        except UnicodeDecodeError as err:
            raise ScenarioError(f"{path}: not a scenario: not UTF-8 text (byte {err.start}); TOML files are UTF-8") from None
        except OSError as err:
            raise ScenarioError(f"{path}: cannot read: {err.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{source}: not valid TOML: {err}") from None
    return parse_scenario(data, source)
