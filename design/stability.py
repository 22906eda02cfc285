"""Closed-loop stability of one joint: the loop as implemented versus the paper's eq. (22).

*Implemented loop.* The plant of one decoupled joint is the exact ZOH discretisation of
ÿ = β·v (β the input-gain error that an inertia mismatch causes through M⁻¹M̂; β = 1 nominal)
with the drives' input delay (``gains.timing["plant_delay_s"]``: Ts under ``next_sync``, the
command computed at k acting over [k+1, k+2); then the loop state also holds v(k−1)).
The controller is the firmware's own joint statements (:class:`firmware.joint_law.JointLaw`,
float64) run with the reference at zero and saturation inactive: it is linear, so its
closed-loop matrix is obtained exactly by stepping it from unit states. The state holds the
plant [y, ẏ] and every memory of the law (its program's state: observer [z1, z2, z3] or
y(k−1), previous [x1, x2, d̂] for the increments, u(k−1)).

*Paper, eq. (22).* A_l = [[Ã − B̃K(H_x + H_I C), 0], [L̃C − B̃_eK(H_x + H_I C), Ã_e − L̃C_e]]
(written K_mpc·B̃ in the paper; only B̃·K_mpc has matching dimensions). It assumes the MPC acts on
the *true* Δx, treats y(k−1) as an input and the design model as the plant, so it separates into
controller and observer poles; it cannot see the one-sample delay of the predictor ESO acting
through the loop, nor the Euler model's error, nor β.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from exohil.design.discretize import delayed_joint_model, extended_model, joint_model
from exohil.design.mpc_gain import prediction_matrices
from exohil.firmware.gains import ControllerGains, JointGains
from exohil.firmware.joint_law import JointLaw
from exohil.model.leg_dynamics import mass_matrix

PLANT_STATE = ("y", "y_rate")
#: β range of a ±20 % error of the whole inertia: M⁻¹M̂ between 1/1.2 and 1/0.8
INERTIA_20PCT = (1 / 1.2, 1 / 0.8)


def input_gain_range(nominal, true_legs, postures) -> tuple[float, float]:
    """Smallest and largest eigenvalue of M(q)⁻¹·M̂(q) over plants ``true_legs`` and postures
    ``postures`` ((θ, φ) pairs in rad).

    Both joints run identical gains, so the linearised two-joint loop decomposes along the
    eigenvectors of B = M⁻¹M̂, each mode a single joint with input gain β = an eigenvalue of B:
    the per-joint analysis is exact over this range. Used with ±20 % draws of every leg
    parameter, where the coupling term m2·l1·l_c2 makes the range far wider than ±20 %.
    """
    lo, hi = math.inf, -math.inf
    for leg in true_legs:
        for theta, phi in postures:
            m = np.array(mass_matrix(leg, theta, phi))[[0, 1, 1, 2]].reshape(2, 2)
            m_hat = np.array(mass_matrix(nominal, theta, phi))[[0, 1, 1, 2]].reshape(2, 2)
            ev = np.linalg.eigvals(np.linalg.solve(m, m_hat)).real
            lo, hi = min(lo, ev.min()), max(hi, ev.max())
    return float(lo), float(hi)


def _law(gains: ControllerGains, joint: JointGains) -> JointLaw:
    return _compiled_law(joint, gains.ts_s, gains.params)


@lru_cache(maxsize=8)
def _compiled_law(joint: JointGains, ts_s: float, params) -> JointLaw:
    """One compiled law per design: a stability report probes it at many β, and every probe
    sets its whole state first, so the same object serves them all."""
    return JointLaw(joint, ts_s, params)


def plant_delay_s(gains: ControllerGains) -> float:
    """The input delay of the drives the gains were designed to run with (s)."""
    return float(gains.timing.get("plant_delay_s", 0.0))


def plant_states(gains: ControllerGains) -> list[str]:
    return [*PLANT_STATE, "v_in_force"] if plant_delay_s(gains) > 0 else list(PLANT_STATE)


def loop_states(gains: ControllerGains) -> list[str]:
    """The loop's state: the plant's [y, ẏ] (and the delayed input v(k−1) when the drives
    delay it), then the law's memories (what its program keeps)."""
    return [*plant_states(gains), *_law(gains, gains.hip).state_names]


def implemented_matrix(gains: ControllerGains, joint: JointGains, beta: float = 1.0) -> np.ndarray:
    """Closed-loop matrix of plant + :class:`JointLaw` over :func:`loop_states`, built by
    probing the law."""
    a_p, b_now, b_late, _, _ = delayed_joint_model(gains.ts_s, "zoh", beta, plant_delay_s(gains))
    law = _law(gains, joint)
    zeros = [0.0] * gains.params.horizon_np
    names = law.state_names
    n_plant = len(plant_states(gains))
    cols = []
    for i in range(n_plant + len(names)):
        x = np.zeros(n_plant + len(names))
        x[i] = 1.0
        law.set_state(dict(zip(names, x[n_plant:])))
        y = x[0]
        if gains.params.reference_feedforward:             # its inputs: r(k), ṙ(k), a(k), all 0 here
            v = law.command_tracking_error(y, 0.0, 0.0, 0.0)
        else:
            v = law.command(y, zeros)
        law.applied(v, y)
        v_late = x[2] if n_plant > 2 else 0.0
        plant = a_p @ x[:2] + b_now[:, 0] * v + b_late[:, 0] * v_late
        after = law.state()
        cols.append([plant[0], plant[1], *([v] if n_plant > 2 else []), *(after[n] for n in names)])
    return np.array(cols).T


def spectral_radius(m: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(m))))


def paper_matrix(gains: ControllerGains, joint: JointGains) -> np.ndarray:
    """A_l of eq. (22) (5×5) from the design model, K_mpc and the observer gain. Eq. (22) has
    no input delay: for a delay-aware design it is formed from the undelayed model, as the
    paper would, and only shows what the paper's test would conclude."""
    p = gains.params
    a, b, e, c = joint_model(gains.ts_s, p.discretisation, p.input_gain)
    h = prediction_matrices(a, b, e, c, p.horizon_np, p.horizon_nc)
    a_e, b_e, c_e = extended_model(gains.ts_s, p.discretisation, p.input_gain)
    k = np.array(joint.k_ref).reshape(1, -1)
    l = np.array(joint.obs_gain).reshape(3, 1)
    fb = k @ (h.hx + h.hi @ c)                                   # K_mpc (H_x + H_I C), eq. (19)
    n = {"fd": 0, "plain": 2}.get(p.observer, 3)                 # observer states in use
    a_e, b_e, c_e, l = a_e[:n, :n], b_e[:n], c_e[:, :n], l[:n]
    top = np.hstack([a - b @ fb, np.zeros((2, n))])              # eq. (20)
    bottom = np.hstack([l @ c - b_e @ fb, a_e - l @ c_e])        # eq. (21)
    return np.vstack([top, bottom])                              # eq. (22)


def stability_report(gains: ControllerGains, beta_ranges: dict[str, tuple[float, float]] | None = None,
                     betas: int = 15) -> dict:
    """Per joint: ρ of the implemented loop at β = 1, its worst value over each named β range
    (geometric grid of ``betas`` points), the stable β interval, and ρ of eq. (22)."""
    beta_ranges = beta_ranges or {"inertia_20pct": INERTIA_20PCT}
    out = {"beta_ranges": {k: [float(v[0]), float(v[1])] for k, v in beta_ranges.items()}}
    for name, joint in (("hip", gains.hip), ("knee", gains.knee)):
        row = {"rho_implemented": spectral_radius(implemented_matrix(gains, joint, 1.0)),
               "rho_eq22": spectral_radius(paper_matrix(gains, joint)),
               "stable_beta_interval": _as_list(stable_interval(gains, joint))}
        for label, (lo, hi) in beta_ranges.items():
            grid = np.geomspace(lo, hi, betas)
            rho = [spectral_radius(implemented_matrix(gains, joint, b)) for b in grid]
            row[f"rho_worst_{label}"] = float(max(rho))
            row[f"beta_worst_{label}"] = float(grid[int(np.argmax(rho))])
        out[name] = row
    return out


def _as_list(interval):
    return [interval[0], interval[1]] if interval else None


def stable_interval(gains: ControllerGains, joint: JointGains, lo: float = 0.02, hi: float = 50.0,
                    points: int = 60) -> tuple[float, float] | None:
    """The contiguous range of input gains β around 1 for which the implemented loop has ρ < 1
    (on a geometric grid), or ``None`` if it is unstable at β = 1."""
    grid = np.geomspace(lo, hi, points)
    stable = [spectral_radius(implemented_matrix(gains, joint, b)) < 1.0 for b in grid]
    i = int(np.argmin(np.abs(np.log(grid))))
    if not stable[i]:
        return None
    a = b = i
    while a > 0 and stable[a - 1]:
        a -= 1
    while b < points - 1 and stable[b + 1]:
        b += 1
    return float(grid[a]), float(grid[b])


def worst_rho(stability: dict, label: str) -> float:
    """Largest ρ of either joint over the β range ``label`` of a stability report."""
    return max(stability[j][f"rho_worst_{label}"] for j in ("hip", "knee"))
