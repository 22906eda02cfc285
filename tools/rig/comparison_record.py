"""``compare.rrd`` / ``step.rrd``: every controller's in-process trace in one recording, a tab each."""
from __future__ import annotations

import math
import uuid
from pathlib import Path

import numpy as np

from exohil.firmware.decoupling import disturbance_torque
from exohil.model.leg_dynamics import absolute_from_joint
from exohil.record.blueprint import comparison_blueprint
from exohil.record.styles import apply_styles
from exohil.record.leg_figure import log_legs
from exohil.record.recorder import RunRecorder

JOINTS = ("hip", "knee")


def record_traces(path: Path, scenario, traces: dict, leg_every: int = 2) -> Path:
    rec = RunRecorder(path, uuid.uuid4().hex, blueprint=comparison_blueprint(list(traces)))
    for name, tr in traces.items():
        apply_styles(rec, [f"/{name}/{j}/{k}/{p}" for j in JOINTS for k, p in (
            ("angle", "reference"), ("angle", "true"), ("angle", "measured"), ("torque", "commanded"),
            ("torque", "applied"), ("disturbance", "human"), ("disturbance", "eso_estimate"))])
        d = tr.diagnostics
        legs = []                        # the cycles whose stick figure is drawn
        for k in range(tr.t_s.size):
            t = float(tr.t_s[k])
            if not np.isfinite(tr.true_rad[k]).all():
                rec.event(k, t, f"{name}: the run diverged here", "ERROR")
                break
            values = {}
            for i, j in enumerate(JOINTS):
                base = f"/{name}/{j}"
                values[f"{base}/angle/reference"] = math.degrees(tr.reference_rad[k, i])
                values[f"{base}/angle/true"] = math.degrees(tr.true_rad[k, i])
                values[f"{base}/angle/measured"] = math.degrees(tr.measured_rad[k, i])
                values[f"{base}/error"] = math.degrees(tr.reference_rad[k, i] - tr.true_rad[k, i])
                values[f"{base}/torque/commanded"] = tr.command_nm[k, i]
                values[f"{base}/torque/applied"] = tr.applied_nm[k, i]
                values[f"{base}/disturbance/human"] = tr.human_nm[k, i]
            if "d_hat_theta" in d:
                theta, phi = absolute_from_joint(*tr.measured_rad[k])
                tau = disturbance_torque(scenario.leg, theta, phi, d["d_hat_theta"][k], d["d_hat_phi"][k])
                values[f"/{name}/hip/disturbance/eso_estimate"], values[f"/{name}/knee/disturbance/eso_estimate"] = tau
            rec.scalars(k, t, values)
            if d.get("saturated") is not None and d["saturated"][k] and (k == 0 or not d["saturated"][k - 1]):
                rec.event(k, t, f"{name}: saturation: torque at its limit", "WARN")
            if k % leg_every == 0:
                legs.append(k)
        log_legs(rec, legs, tr.t_s[legs], scenario.leg.thigh_length_m, scenario.leg.shank_length_m,
                 tr.measured_rad[legs], tr.reference_rad[legs], root=f"/{name}/leg")
    rec.close()
    return path
