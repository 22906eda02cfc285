"""Every controller the firmware can run: name -> parameters, their defaults, and constructor.

The scenario loader validates ``[controller.<name>]`` against the parameter dataclass, starting
from the name's defaults; the in-process loop and the firmware process build controllers
through :func:`build_controller`. Controllers with ``needs_gains`` run on a gains file computed
offline (``exohil gains``); the firmware never computes gains itself.

Here each controller has its *structure*, the same at every period. Its *design* (Np, q, ω_o, or
a PID's ω_c) is chosen for each control period and drive timing by the one design rule of
``docs/paper-notes.md`` (``exohil tune``) and looked up in ``design/designs.toml``
(:meth:`ControllerSpec.default_params`).
"""
from __future__ import annotations

from dataclasses import dataclass

from exohil.design.designs import DESIGN_KEYS, horizon_for, lookup, missing
from exohil.firmware.computed_torque import ComputedTorqueParams, ComputedTorquePD
from exohil.firmware.mpc_params import MpcParams
from exohil.firmware.observer_mpc import ObserverMpc
from exohil.firmware.pid import PidController, PidParams


@dataclass(frozen=True)
class ControllerSpec:
    params_cls: type
    defaults: dict
    summary: str
    needs_gains: bool = False
    #: Np rule of an MPC (design/designs.py): "scaled" keeps the 50 ms horizon, "literal" the paper's Np = 5
    horizon: str = "scaled"

    def design_keys(self) -> tuple[str, ...]:
        """The knobs a design chooses for this controller (none for the computed-torque demo)."""
        keys = DESIGN_KEYS.get(self.params_cls.__name__, ())
        return tuple(k for k in keys if not (k == "omega_o_rad_s" and self.defaults.get("observer") == "fd"))

    def rule_params(self, ts_s: float, **changes):
        """The structure with the horizon rule's Np for ``ts_s``: where the design rule starts."""
        values = dict(self.defaults)
        if "horizon_np" in self.design_keys():
            values["horizon_np"] = horizon_for(self.horizon, ts_s)
        return self.params_cls(**{**values, **changes})

    def default_params(self, ts_s: float, rpdo_apply: str, given: dict | None = None):
        """Parameters for a run at ``ts_s`` under drive timing ``rpdo_apply``: the structure, the
        design for that period (design/designs.toml), then ``given`` (a scenario's
        ``[controller.<name>]`` keys). Without a design for the period, ``given`` must set every
        design knob; else :class:`DesignMissing`."""
        given = dict(given or {})
        keys = self.design_keys()
        if all(k in given for k in keys):              # a whole design of the scenario's own
            return self.rule_params(ts_s, **given)
        design = lookup(self.name, ts_s, rpdo_apply)
        if design is None:
            raise missing(self.name, ts_s, rpdo_apply)
        return self.rule_params(ts_s, **{**design, **given})

    @property
    def name(self) -> str:
        return next(n for n, s in CONTROLLERS.items() if s is self)


PAPER_MPC = dict(discretisation="euler", observer_form="predictor", use_delta_d=False,
                 compensate_disturbance=False, feedforward=False, delay_aware=False)

#: the improved design (``eso_mpc``) without its tuned values: ``mpc_ff`` and ``eso_mpc_sensor`` differ
#: from it in one respect each
IMPROVED = dict(discretisation="zoh", observer="eso", observer_form="current", use_delta_d=False,
                compensate_disturbance=True, feedforward=True, prefilter_s=0.5, saturation="direction")

CONTROLLERS: dict[str, ControllerSpec] = {
    "ct_pd": ControllerSpec(ComputedTorqueParams, {}, "computed-torque PD on the nominal model (demo)"),
    "pid": ControllerSpec(PidParams, dict(fuzzy=False), "PID per decoupled joint"),
    "fuzzy_pid": ControllerSpec(PidParams, dict(fuzzy=True),
                                "fuzzy self-tuning PID per decoupled joint (paper's baseline)"),
    "mpc_fd": ControllerSpec(MpcParams, dict(PAPER_MPC, observer="fd"),
                             "conventional MPC, Δx from finite differences of the encoder", True),
    "mpc_observer": ControllerSpec(MpcParams, dict(PAPER_MPC, observer="plain"),
                                   "conventional MPC, Δx from an observer without disturbance state", True),
    "eso_mpc_paper": ControllerSpec(MpcParams, dict(PAPER_MPC, observer="eso", use_delta_d=True),
                                    "the paper's ESO-MPC: Euler model, one-sample-late ESO (eq. 11)", True,
                                    "literal"),
    "eso_mpc": ControllerSpec(MpcParams, dict(IMPROVED),
                              "improved ESO-MPC: ZOH model, current ESO, full d̂ compensation, "
                              "gravity/Coriolis feed-forward, step prefilter, direction-preserving "
                              "saturation", True),
    "mpc_ff": ControllerSpec(MpcParams, dict(IMPROVED, observer="plain", compensate_disturbance=False),
                             "conventional MPC built like eso_mpc (ZOH, current observer, feed-forward, "
                             "prefilter) without the disturbance state: what the ESO itself adds", True),
    "eso_mpc_sensor": ControllerSpec(MpcParams, dict(IMPROVED, torque_sensor_ff=True),
                                     "eso_mpc with the measured interaction torque fed forward (torque "
                                     "sensor node); ESO-only while the sensor is lost", True),
}

#: the controllers that run in both arithmetic modes (float64 and the integer model)
FIXED_POINT = tuple(n for n, s in CONTROLLERS.items() if s.needs_gains)

#: the controllers of ``exohil compare``, in the order of the table
COMPARED = ("pid", "fuzzy_pid", "mpc_fd", "mpc_observer", "eso_mpc_paper", "mpc_ff", "eso_mpc", "eso_mpc_sensor")


def uses_torque_sensor(params) -> bool:
    """Whether a controller with ``params`` reads the torque sensor node."""
    return bool(getattr(params, "torque_sensor_ff", False))


def scenario_controller(scenario, gains, arith: str, name: str | None = None):
    """Controller ``name`` (default: the scenario's) built from the scenario as the firmware
    process runs it: in process (``tools/rig/closed_loop.py``), in the firmware, in ``replay``."""
    from exohil.model.reference import build_reference
    name = name or scenario.controller.name
    return build_controller(name, scenario.params_for(name), scenario.leg, build_reference(scenario),
                            scenario.run.ts_s, scenario.actuators.limits_nm, gains, arith,
                            scenario.drives.rpdo_apply, scenario.run.start_blend_s, scenario.supervisor)


class ArithError(ValueError):
    """An arithmetic the controller has no form for (one line)."""


def check_arith(name: str, arith: str) -> None:
    """Refuse fixed point for a controller that runs in float only."""
    if arith != "float" and name not in FIXED_POINT:
        raise ArithError(f"--arith {arith}: controller {name!r} runs in float only "
                         f"(fixed point covers {', '.join(FIXED_POINT)})")


def build_controller(name: str, params, nominal, reference, ts_s: float, limits_nm: tuple[float, float],
                     gains=None, arith: str = "float", rpdo_apply: str | None = None, start_blend_s: float = 0.0,
                     limits=None):
    """A ready controller ``name``; ``gains`` (a :class:`firmware.gains.ControllerGains`) is
    required for the observer + MPC controllers, which run in ``arith`` ("float" or "fixed",
    the bit-accurate integer model); the others are float only. Gains designed for another drive
    timing than ``rpdo_apply`` (the scenario's ``[drives] rpdo_apply``) are refused. The
    reference starts at the pose measured at reset and blends into the plan over
    ``start_blend_s`` (the computed-torque demo follows the plan directly)."""
    check_arith(name, arith)
    if name == "ct_pd":
        return ComputedTorquePD(params, nominal, reference, ts_s, limits_nm)
    if name in ("pid", "fuzzy_pid"):
        return PidController(params, nominal, reference, ts_s, limits_nm, name=name, start_blend_s=start_blend_s)
    if gains is None:
        raise ValueError(f"controller {name!r} needs a gains file (exohil gains)")
    gains.check_matches(name, ts_s, params, rpdo_apply=rpdo_apply)
    return ObserverMpc(gains, nominal, reference, ts_s, limits_nm, arith, start_blend_s=start_blend_s, limits=limits)
