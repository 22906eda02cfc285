"""The gains file: everything the firmware needs to run an observer + MPC controller, computed
offline by ``exohil gains`` (``design/``). The firmware only loads it; it never computes gains.

The file is JSON and records what it was made from (controller, Ts, every parameter); the
loader refuses a file made for another Ts or other parameters, in one line.
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from exohil.firmware.mpc_params import MpcParams
from exohil.model.fields import shown

FORMAT = "exohil-gains/2"
#: the largest |gain| on an angle a file may hold: one count of a 2^20 encoder (6.0 µrad) times
#: it must stay inside the integer model's acceleration range, ±8192 rad/s² (firmware/qformats.py)
#: -- 1.4e9; the shipped designs' largest is 5.5e4 (eso_mpc_paper's k_x at 2 ms)
MAX_GAIN = 8192 / (2 * math.pi / 2 ** 20)


class GainsError(ValueError):
    """A gains file that cannot be used (one line)."""


@dataclass(frozen=True)
class JointGains:
    """One joint's precomputed matrices (row-major lists of floats).

    phi (3×3) and gamma (3) are the observer's Ã_e, B̃_e (eq. (11)); obs_gain (3) its L̃ or L_c;
    k_ref (Np) is K_mpc of eq. (18); k_x (2) = K_mpc·H_x, k_y = K_mpc·H_I, k_d = K_mpc·H_d;
    b0 the input gain they were designed for. A delay-aware design (input delay τ > 0) adds
    gamma_late (3), B̃_e1 of the input of the last period, and k_u = K_mpc·H_x on Δv(k−1),
    the delayed-input state of the augmented model (``design/discretize.py``); both are 0
    otherwise.
    """
    phi: tuple
    gamma: tuple
    obs_gain: tuple
    k_ref: tuple
    k_x: tuple
    k_y: float
    k_d: float
    b0: float = 1.0
    gamma_late: tuple = (0.0, 0.0, 0.0)
    k_u: float = 0.0

    @property
    def delayed(self) -> bool:
        """Designed for an input delay: the law keeps the last input and its increment."""
        return any(self.gamma_late) or self.k_u != 0.0


@dataclass(frozen=True)
class ControllerGains:
    controller: str
    ts_s: float
    params: MpcParams
    hip: JointGains
    knee: JointGains
    stability: dict
    timing: dict = dataclasses.field(default_factory=dict)   # drive timing and the design's input delay

    def to_json(self) -> str:
        doc = {"format": FORMAT, "controller": self.controller, "ts_s": self.ts_s,
               "timing": self.timing, "params": dataclasses.asdict(self.params),
               "hip": dataclasses.asdict(self.hip), "knee": dataclasses.asdict(self.knee),
               "stability": self.stability}
        return json.dumps(doc, indent=2) + "\n"

    @classmethod
    def from_json(cls, text: str, source: str = "gains") -> "ControllerGains":
        try:
            doc = json.loads(text)
            if not isinstance(doc, dict) or doc.get("format") != FORMAT:
                got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
                raise GainsError(f"{source}: format: expected {FORMAT!r}, got {got!r}")
            params = MpcParams(**doc["params"])
            joints = {j: _joint_gains(doc[j], params.horizon_np, f"{source}: {j}") for j in ("hip", "knee")}
            ts_s = float(doc["ts_s"])
            if not math.isfinite(ts_s) or ts_s <= 0:
                raise GainsError(f"{source}: ts_s = {ts_s}: expected a period > 0 s")
            for j, g in joints.items():
                check_design(g, ts_s, params, f"{source}: {j}")
            return cls(doc["controller"], ts_s, params, joints["hip"], joints["knee"], doc.get("stability", {}),
                       dict(doc["timing"]))
        except GainsError:
            raise
        except KeyError as err:
            raise GainsError(f"{source}: not a valid gains file (no {err})") from None
        except (TypeError, ValueError, AttributeError) as err:
            raise GainsError(f"{source}: not a valid gains file ({err})") from None

    def check_matches(self, controller: str, ts_s: float, params: MpcParams, source: str = "gains",
                      rpdo_apply: str | None = None) -> None:
        """Refuse gains made for another controller, Ts, parameters or drive timing."""
        if self.controller != controller:
            raise GainsError(f"{source}: made for controller {self.controller!r}, the scenario runs {controller!r}")
        if abs(self.ts_s - ts_s) > 1e-12:
            raise GainsError(f"{source}: made for Ts = {self.ts_s} s, the scenario has Ts = {ts_s} s")
        made_for = self.timing.get("rpdo_apply")
        if rpdo_apply is not None and made_for != rpdo_apply:
            raise GainsError(f"{source}: designed for drive timing rpdo_apply = {made_for!r}, the scenario's "
                             f"[drives] rpdo_apply is {rpdo_apply!r} (run exohil gains for it)")
        if self.params != params:
            diff = [f.name for f in dataclasses.fields(params) if getattr(params, f.name) != getattr(self.params, f.name)]
            raise GainsError(f"{source}: made with other [controller.{controller}] parameters: {', '.join(diff)}")


def check_design(g: JointGains, ts_s: float, params: MpcParams, where: str) -> None:
    """Refuse gains that no design makes: Ã_e (eq. (11)) must be the integrator chain of its
    Ts (ones on the diagonal, Ts above it, 0 or Ts²/2 in the corner, zeros below); the
    observer's error matrix (Ã_e − L·C_e, or Ã_e − L_c·C_e·Ã_e for the current form) must have
    no pole outside the unit circle; no gain beyond ``MAX_GAIN``."""
    phi = np.array(g.phi).reshape(3, 3)
    chain = np.array([[1.0, ts_s, phi[0, 2]], [0.0, 1.0, ts_s], [0.0, 0.0, 1.0]])
    if not (np.allclose(phi, chain, rtol=1e-9, atol=1e-12) and -1e-12 <= phi[0, 2] <= ts_s ** 2 / 2 * (1 + 1e-9)):
        raise GainsError(f"{where}: phi = {list(g.phi)}: expected the extended model of eq. (11) for "
                         f"Ts = {ts_s} s ([1, Ts, 0 or Ts²/2; 0, 1, Ts; 0, 0, 1])")
    c = np.array([[1.0, 0.0, 0.0]])
    gain = np.array(g.obs_gain).reshape(3, 1)
    error = phi - gain @ c @ phi if params.observer_form == "current" else phi - gain @ c
    radius = max(abs(np.linalg.eigvals(error)))
    if not radius <= 1 + 1e-9:
        raise GainsError(f"{where}: obs_gain = {list(g.obs_gain)}: the observer's error poles reach "
                         f"|λ| = {radius:.4g}; expected a stable observer (|λ| <= 1)")
    for name in ("gamma", "k_ref", "k_x", "k_y", "k_d", "b0", "gamma_late", "k_u"):
        value = getattr(g, name)
        if max(abs(x) for x in (value if isinstance(value, tuple) else (value,))) > MAX_GAIN:
            raise GainsError(f"{where}: {name} = {shown(list(value) if isinstance(value, tuple) else value)}: "
                             f"expected every value within ±{MAX_GAIN:.3g}")


def _joint_gains(doc, horizon_np: int, where: str) -> JointGains:
    """One joint's gains, every value a finite number and every vector of its length."""
    if not isinstance(doc, dict):
        raise GainsError(f"{where}: expected an object of gains, got {type(doc).__name__}")
    lengths = {"phi": 9, "gamma": 3, "obs_gain": 3, "k_ref": horizon_np, "k_x": 2, "gamma_late": 3}
    values = {}
    for name, value in doc.items():
        if name not in lengths and name not in ("k_y", "k_d", "b0", "k_u"):
            raise GainsError(f"{where}: unknown entry {name!r}")
        numbers = value if name in lengths else [value]
        if not isinstance(numbers, list) or (name in lengths and len(numbers) != lengths[name]):
            raise GainsError(f"{where}: {name} = {value!r}: expected "
                             + (f"a list of {lengths[name]} numbers" if name in lengths else "a number"))
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in numbers):
            raise GainsError(f"{where}: {name} = {value!r}: expected "
                             + ("finite numbers" if name in lengths else "a finite number"))
        values[name] = tuple(float(x) for x in numbers) if name in lengths else float(value)
    return JointGains(**values)


def load_gains(path: str | Path) -> ControllerGains:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise GainsError(f"{path}: cannot read gains file: {err.strerror}") from None
    except UnicodeDecodeError as err:
        raise GainsError(f"{path}: not a gains file: not UTF-8 text (byte {err.start})") from None
    return ControllerGains.from_json(text, str(path))
