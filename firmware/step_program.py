"""The observer + incremental MPC controller step, written once (``firmware/arith/program.py``):
the firmware runs it in float64 or as the bit-accurate integer model of a Cortex-M4 without FPU,
and ``exohil gains --c-source`` emits it as C. Every equation of the control law is here.

Per control period: measured joint angles → paper coordinates (θ, φ) → per joint, the observer
estimate and the incremental MPC (:func:`joint_command`) → torques by decoupling (eq. (3)) plus
the nominal gravity/Coriolis torques → motor torques → rate limit and saturation (per joint, or one
factor for both so the torque vector keeps its direction) → the virtual
accelerations the clamped torques give (eq. (1)–(2), anti-windup) → per joint, the law continues
from them and the observer advances (:func:`joint_applied`).

The nominal model enters as constants from ``model/leg_dynamics.py`` (a, b, c, the gravity
moments) and as lookup tables of functions of q_knee = θ − φ; the mass matrix
M̂ = [[a, b·cos(θ−φ)], [b·cos(θ−φ), c]] and the bias torques are restated here in the program's
arithmetic (a test checks the float program against ``model/leg_dynamics.py``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from exohil.firmware.arith.program import Builder, Program
from exohil.firmware.gains import ControllerGains, JointGains
from exohil.firmware.mpc_params import MpcParams
from exohil.model.leg_dynamics import gravity_terms, inertia_terms

JOINTS = ("hip", "knee")


@dataclass(frozen=True)
class Options:
    """What the statements of one joint depend on (from :class:`MpcParams`)."""
    observer: str              # eso, plain, fd
    current: bool              # current-form observer (else the predictor of eq. (11))
    use_delta_d: bool
    compensate: bool
    reference_ff: bool
    horizon_np: int
    delayed: bool = False      # designed for an input delay (the drives' RPDO timing)

    @classmethod
    def of(cls, p: MpcParams, joint: JointGains) -> "Options":
        return cls(p.observer, p.observer_form == "current", p.use_delta_d, p.compensate_disturbance,
                   p.reference_feedforward, p.horizon_np, joint.delayed)

    @property
    def has_observer(self) -> bool:
        return self.observer != "fd"


def joint_constants(b: Builder, j: str, g: JointGains, ts_s: float) -> None:
    """The gains of joint prefix ``j`` (e.g. "hip_") as named constants of the program."""
    for i in range(3):
        for k in range(3):
            b.const(f"{j}phi_{i}{k}", "phi", g.phi[3 * i + k])
        b.const(f"{j}gamma_{i}", "gamma", g.gamma[i])
        if g.delayed:
            b.const(f"{j}gamma_late_{i}", "gamma", g.gamma_late[i])
        b.const(f"{j}l{i + 1}", f"l{i + 1}", g.obs_gain[i])
    if g.delayed:
        b.const(f"{j}k_u", "k_u", g.k_u)
    for i, v in enumerate(g.k_ref):
        b.const(f"{j}k_ref_{i}", "k_ref", v)
    b.const(f"{j}k_x1", "k_x1", g.k_x[0])
    b.const(f"{j}k_x2", "k_x2", g.k_x[1])
    b.const(f"{j}k_y", "k_y", g.k_y)
    b.const(f"{j}k_d", "k_d", g.k_d)
    b.const(f"{j}inv_b0", "inv_b0", 1.0 / g.b0)
    b.const(f"{j}inv_ts", "inv_ts", 1.0 / ts_s)


def joint_inputs(b: Builder, j: str, o: Options) -> None:
    """Reference inputs of one joint: X_r(k+1..k+Np) (rad), or with reference feed-forward
    r(k) (rad), ṙ(k) (rad/s) and the reference acceleration a(k) (rad/s²)."""
    if o.reference_ff:
        b.input(f"{j}r", "angle")
        b.input(f"{j}r_rate", "rate")
        b.input(f"{j}a_ff", "acceleration")
    else:
        for i in range(o.horizon_np):
            b.input(f"{j}ref_{i}", "angle")


def joint_state(b: Builder, j: str, o: Options) -> None:
    if o.has_observer:
        b.state(f"{j}z1", "angle")               # observer (predicted) state [y, ẏ, d]
        b.state(f"{j}z2", "rate")
        if o.observer == "eso":
            b.state(f"{j}z3", "acceleration")
    else:
        b.state(f"{j}y_prev", "angle")
    b.state(f"{j}x1_prev", "angle")              # x(k−1) and d̂(k−1) of the increments
    b.state(f"{j}x2_prev", "rate")
    if o.use_delta_d and o.observer == "eso":
        b.state(f"{j}d_prev", "acceleration")
    b.state(f"{j}u_prev", "acceleration")        # MPC output of the last step as applied
    if o.delayed:                                # the input still to act, and its increment
        b.state(f"{j}va_prev", "acceleration")   # v(k−1) as applied: in force over [k, k+1)
        b.state(f"{j}du_prev", "acceleration")   # Δu(k−1), the delayed-input state of the MPC


def joint_command(b: Builder, j: str, y: str, o: Options) -> dict[str, str]:
    """Estimate and MPC of one joint from its measured angle ``y`` (rad): the virtual
    acceleration v(k) (rad/s²). Returns the names the rest of the step uses."""
    n = {}
    if o.observer == "fd":                      # x(k) = [y(k), (y(k) − y(k−1))/Ts]
        b.let(f"{j}dy", "angle", f"{y} - {j}y_prev")
        e1, e2, e3 = y, b.let(f"{j}e2", "rate", f"{j}inv_ts*{j}dy"), None
        b.next_state(f"{j}y_prev", y)
        n["y_pred"] = b.let(f"{j}y_pred", "angle", f"{y} + {j}dy")    # y(k+1) extrapolated
    else:
        innov = b.let(f"{j}innov", "angle", f"{y} - {j}z1")
        n["innov"] = innov
        if o.current:                           # current form: corrected with y(k) first
            cur = "current-form ESO, beyond eq. (11)"
            e1 = b.let(f"{j}e1", "angle", f"{j}z1 + {j}l1*{innov}", cur)
            e2 = b.let(f"{j}e2", "rate", f"{j}z2 + {j}l2*{innov}", cur)
            e3 = b.let(f"{j}e3", "acceleration", f"{j}z3 + {j}l3*{innov}", cur) if o.observer == "eso" else None
        else:
            e1, e2, e3 = predictor_estimates(j, o)
    if o.reference_ff:                          # the MPC regulates the error to r(k), ṙ(k)
        x1 = b.let(f"{j}x1", "angle", f"{e1} - {j}r")
        x2 = b.let(f"{j}x2", "rate", f"{e2} - {j}r_rate")
        ey = b.let(f"{j}ey", "angle", f"{y} - {j}r")
    else:
        x1, x2, ey = e1, e2, y
    dx1 = b.let(f"{j}dx1", "angle", f"{x1} - {j}x1_prev", "eq. (12)")
    dx2 = b.let(f"{j}dx2", "rate", f"{x2} - {j}x2_prev", "eq. (12)")
    b.next_state(f"{j}x1_prev", x1)
    b.next_state(f"{j}x2_prev", x2)
    terms = [] if o.reference_ff else [f"{j}k_ref_{i}*{j}ref_{i}" for i in range(o.horizon_np)]
    terms += [f"-{j}k_x1*{dx1}", f"-{j}k_x2*{dx2}", f"-{j}k_y*{ey}"]
    if o.use_delta_d and e3 is not None:
        dd = b.let(f"{j}dd", "acceleration", f"{e3} - {j}d_prev", "eq. (12)")
        b.next_state(f"{j}d_prev", e3)
        terms.append(f"-{j}k_d*{dd}")
    if o.delayed:                               # augmented model [Δx, Δu(k−1)], design/discretize.py
        terms.append(f"-{j}k_u*{j}du_prev")
    du = b.let(f"{j}du", "acceleration", _sum(terms),
               "eq. (17)-(18), delay-aware" if o.delayed else "eq. (17)-(18)")
    u = b.let(f"{j}u", "acceleration", f"{j}u_prev + {du}", "eq. (18)")
    v_terms = [u]
    if o.reference_ff:                          # reference acceleration, in input units
        n["aff"] = b.let(f"{j}aff", "acceleration", f"{j}inv_b0*{j}a_ff")
        v_terms.append(n["aff"])
    if o.compensate and e3 is not None:         # full disturbance compensation: − d̂/b0
        v_terms.append(f"-{j}inv_b0*{e3}")
    n["v"] = b.let(f"{j}v", "acceleration", _sum(v_terms))
    n.update(e1=e1, e2=e2, e3=e3)
    return n


def _sum(terms: list[str]) -> str:
    """'a', '-b', 'c' → 'a - b + c'."""
    return " ".join([terms[0]] + [f"- {t[1:]}" if t.startswith("-") else f"+ {t}" for t in terms[1:]])


def predictor_estimates(j: str, o: Options) -> tuple[str, str, str | None]:
    """eq. (11): the estimate used at step k is the observer state formed at step k−1 (the
    plain observer has no disturbance state: it stays 0 from reset)."""
    return f"{j}z1", f"{j}z2", (f"{j}z3" if o.observer == "eso" else None)


def joint_applied(b: Builder, j: str, y: str, va: str, n: dict[str, str], o: Options) -> None:
    """Continue the incremental law from the applied virtual acceleration ``va`` (rad/s²;
    anti-windup) and advance the observer."""
    terms = [va]
    if "aff" in n:
        terms.append(f"-{n['aff']}")
    if o.compensate and n["e3"] is not None:
        terms.append(f"{j}inv_b0*{n['e3']}")
    u_next = va if len(terms) == 1 else b.let(f"{j}u_applied", "acceleration", _sum(terms))
    b.next_state(f"{j}u_prev", u_next)
    if o.delayed:
        b.next_state(f"{j}du_prev", b.let(f"{j}du_applied", "acceleration", f"{u_next} - {j}u_prev"))
        b.next_state(f"{j}va_prev", va)
    if not o.has_observer:
        return
    # current form: Ã_e·x̂(k) + B̃_e·v; predictor, eq. (11): Ã_e·z + B̃_e·v + L̃·(y − z1)
    src = (n["e1"], n["e2"], n["e3"]) if o.current else predictor_estimates(j, o)
    for i, fmt in enumerate(("angle", "rate", "acceleration")[:3 if o.observer == "eso" else 2]):
        terms = [f"{j}phi_{i}{k}*{s}" for k, s in enumerate(src) if s is not None]
        terms.append(f"{j}gamma_{i}*{va}")
        if o.delayed:                           # driven by the input in force, v(k−1) for a part
            terms.append(f"{j}gamma_late_{i}*{j}va_prev")
        if not o.current:
            terms.append(f"{j}l{i + 1}*{n['innov']}")
        eq = "eq. (11)" if not o.current else "eq. (11), current form"
        b.next_state(f"{j}z{i + 1}", b.let(f"{j}z{i + 1}_next", fmt, _sum(terms), eq))
    # the measurement expected at k+1: the observer's prediction plus this period's innovation
    # (innovations of a slowly varying disturbance error are correlated: holding it keeps the
    # correction, and so the command, on its course through a missing sample)
    n["y_pred"] = b.let(f"{j}y_pred", "angle", f"{j}z1_next + {n['innov']}")


class InverseDeterminant:
    """1/det M̂(q_knee) = 1/(a·c − b²·cos²(θ − φ)) = −γ of eq. (1), a periodic function of q_knee."""

    def __init__(self, a: float, b: float, c: float):
        self.a, self.b, self.c = a, b, c

    def __call__(self, q_knee_rad: float) -> float:
        cos = math.cos(q_knee_rad)
        return -1.0 / (self.b * self.b * cos * cos - self.a * self.c)      # −γ, eq. (1)


def leg_constants(b: Builder, nominal) -> None:
    """The nominal leg: a, b, c of M̂ and the gravity moments (``model/leg_dynamics.py``), and
    the tables of sin, cos and 1/det M̂ (functions of an angle)."""
    a, bb, c = inertia_terms(nominal)
    g1, g2 = gravity_terms(nominal)
    for name, value in (("a", a), ("b", bb), ("c", c)):
        b.const(name, "leg_inertia", value)
    b.const("g1", "gravity_moment", g1)
    b.const("g2", "gravity_moment", g2)
    b.table("sin", "trig", math.sin, "sin(x)")
    b.table("cos", "trig", math.cos, "cos(x)")
    b.table("inv_det", "inv_det", InverseDeterminant(a, bb, c), "1/det M̂ = −γ of eq. (1)")


def coupling(b: Builder, rel: str) -> str:
    """M̂12 = b·cos(θ − φ) (kg·m²) of the nominal mass matrix, ``rel`` = θ − φ."""
    b.let("cos_rel", "trig", f"cos({rel})")
    return b.let("m12", "coupling", "b*cos_rel")


def decouple(b: Builder, rel: str, v1: str, v2: str) -> tuple[str, str, str]:
    """Generalised torques (τ1, τ2) in N·m for the virtual accelerations v (rad/s²), u = M̂(q)·v
    (``rel`` = θ − φ); returns (τ1, τ2, M̂12)."""
    m12 = coupling(b, rel)
    tau1 = b.let("tau1", "torque", f"a*{v1} + m12*{v2}", "eq. (3)")
    tau2 = b.let("tau2", "torque", f"m12*{v1} + c*{v2}", "eq. (3)")
    return tau1, tau2, m12


def recouple(b: Builder, rel: str, m12: str, tau1: str, tau2: str, v1: str, v2: str) -> None:
    """The virtual accelerations ``v1``, ``v2`` (rad/s²) that generalised torques give:
    v = γ·D·τ = M̂⁻¹·τ, with −γ = 1/det M̂ from its table and −D the adjugate of M̂ (eq. (2))."""
    b.let("inv_det_m", "inv_det", f"inv_det({rel})")
    b.let("adj1", "adjugate_torque", f"c*{tau1} - {m12}*{tau2}", "eq. (2)")
    b.let("adj2", "adjugate_torque", f"a*{tau2} - {m12}*{tau1}", "eq. (2)")
    b.let(v1, "acceleration", "inv_det_m*adj1", "eq. (1)")
    b.let(v2, "acceleration", "inv_det_m*adj2", "eq. (1)")


def bias(b: Builder, theta: str, phi: str, rel: str, theta_rate: str, phi_rate: str) -> tuple[str, str]:
    """The nominal Coriolis/centrifugal plus gravity torques (h1, h2) in N·m of the Lagrange
    equations (``model.leg_dynamics.bias_torques``, restated in the program's arithmetic)."""
    b.let("sin_rel", "trig", f"sin({rel})")
    b.let("sin_theta", "trig", f"sin({theta})")
    b.let("sin_phi", "trig", f"sin({phi})")
    b.let("b_sin", "coupling", "b*sin_rel")
    b.let("w1_sq", "rate_sq", f"{theta_rate}*{theta_rate}")
    b.let("w2_sq", "rate_sq", f"{phi_rate}*{phi_rate}")
    h1 = b.let("h1", "torque", "b_sin*w2_sq + g1*sin_theta")
    h2 = b.let("h2", "torque", "-b_sin*w1_sq + g2*sin_phi")
    return h1, h2


def controller_program(gains: ControllerGains, nominal, ts_s: float, limits_nm: tuple[float, float],
                       anti_windup: bool = True) -> Program:
    """The whole step of an observer + MPC controller; inputs the measured joint angles
    (hip flexion, knee flexion; rad) and the reference inputs of each joint; outputs the motor
    torques (N·m) and the estimates. ``anti_windup=False`` lets the law continue from its own
    command instead of the clamped torque (for the test that shows why it is needed)."""
    p = gains.params
    o = Options.of(p, gains.hip)
    b = Builder(gains.controller)
    leg_constants(b, nominal)
    for j, limit in zip(JOINTS, limits_nm):
        b.const(f"{j}_limit", "torque_limit", limit)
        b.const(f"{j}_limit_neg", "torque_limit", -limit)
    if p.torque_rate_limit_nm > 0:
        b.const("rate_step", "torque_limit", p.torque_rate_limit_nm)
        b.const("rate_step_neg", "torque_limit", -p.torque_rate_limit_nm)
    for j, jg in zip(JOINTS, (gains.hip, gains.knee)):
        joint_constants(b, f"{j}_", jg, ts_s)

    b.input("y_hip", "angle")                   # measured hip flexion = θ
    b.input("y_knee", "angle")                  # measured knee flexion = θ − φ
    if p.torque_sensor_ff:                      # measured interaction torques at the joints (N·m),
        b.input("hip_tau_meas", "torque")       # the motor torques that cancel the human
        b.input("knee_tau_meas", "torque")      # (plant/torque_sensor.py; firmware/torque_feedforward.py)
    for j in JOINTS:
        joint_inputs(b, f"{j}_", o)
    for j in JOINTS:
        joint_state(b, f"{j}_", o)
    rate_limited = p.torque_rate_limit_nm > 0
    if rate_limited:
        b.state("hip_last", "torque")           # motor torques of the last period
        b.state("knee_last", "torque")

    theta = "y_hip"
    phi = b.let("phi", "angle", "y_hip - y_knee")             # φ = θ − q_knee
    rel = "y_knee"                                            # θ − φ
    hip = joint_command(b, "hip_", theta, o)
    knee = joint_command(b, "knee_", phi, o)
    tau1, tau2, m12 = decouple(b, rel, hip["v"], knee["v"])
    if p.feedforward:                                         # nominal Coriolis + gravity torques
        h1, h2 = bias(b, theta, phi, rel, hip["e2"], knee["e2"])
        t1 = b.let("tau1_ff", "torque", f"{tau1} + {h1}")
        t2 = b.let("tau2_ff", "torque", f"{tau2} + {h2}")
    else:
        t1, t2 = tau1, tau2
    if p.torque_sensor_ff:                      # the measured human torque fed forward at the joints
        b.let("hip_cmd", "torque", f"{t1} + {t2} + hip_tau_meas")     # T_h = τ1 + τ2 (model.leg_dynamics)
        b.let("knee_cmd", "torque", f"knee_tau_meas - {t2}")           # T_k = −τ2
    else:
        b.let("hip_cmd", "torque", f"{t1} + {t2}")           # T_h = τ1 + τ2 (model.leg_dynamics)
        b.let("knee_cmd", "torque", f"-{t2}")                # T_k = −τ2
    for j in JOINTS:
        cmd = f"{j}_cmd"
        if rate_limited:
            b.let(f"{j}_lo", "torque", f"{j}_last + rate_step_neg")
            b.let(f"{j}_hi", "torque", f"{j}_last + rate_step")
            cmd = b.let(f"{j}_rated", "torque", f"clamp({j}_cmd, {j}_lo, {j}_hi)")
        b.let(f"{j}_out", "torque", f"clamp({cmd}, {j}_limit_neg, {j}_limit)")
    if p.saturation == "direction":         # one factor for both joints: the torque vector keeps its direction
        wanted = [f"{j}_rated" if rate_limited else f"{j}_cmd" for j in JOINTS]
        b.const("scale_zero", "scale", 0.0)
        with b.when(f"hip_out != {wanted[0]} or knee_out != {wanted[1]}"):
            for j, w in zip(JOINTS, wanted):
                b.let(f"{j}_shrink", "scale", f"shrink({j}_out, {w})")
            b.let("torque_scale", "scale", "clamp(hip_shrink, scale_zero, knee_shrink)")     # the smaller factor
            for j, w in zip(JOINTS, wanted):        # clamped again: in float, factor·wanted can exceed by an ulp
                b.let(f"{j}_scaled", "torque", f"torque_scale*{w}")
                b.let(f"{j}_out", "torque", f"clamp({j}_scaled, {j}_limit_neg, {j}_limit)")
    if rate_limited:
        for j in JOINTS:
            b.next_state(f"{j}_last", f"{j}_out")
    va_hip = b.let("hip_va", "acceleration", hip["v"])
    va_knee = b.let("knee_va", "acceleration", knee["v"])
    if anti_windup:
        with b.when("hip_out != hip_cmd or knee_out != knee_cmd"):    # v the clamped torques give
            # τ1 = T_h + T_k, τ2 = −T_k (model.leg_dynamics), less the feed-forward terms
            hip_out, knee_out = "hip_out", "knee_out"
            if p.torque_sensor_ff:
                hip_out = b.let("hip_out_law", "torque", "hip_out - hip_tau_meas")
                knee_out = b.let("knee_out_law", "torque", "knee_out - knee_tau_meas")
            r1 = b.let("tau1_applied", "torque", f"{hip_out} + {knee_out}" + (" - h1" if p.feedforward else ""))
            r2 = b.let("tau2_applied", "torque", f"-{knee_out}" + (" - h2" if p.feedforward else ""))
            recouple(b, rel, m12, r1, r2, va_hip, va_knee)
    joint_applied(b, "hip_", theta, va_hip, hip, o)
    joint_applied(b, "knee_", phi, va_knee, knee, o)
    # the measurement the next step expects (hip flexion θ, knee flexion θ − φ): what the
    # firmware feeds it when a sample is missing, so the law advances on prediction only
    b.let("pred_y_knee", "angle", f"{hip['y_pred']} - {knee['y_pred']}")
    estimates = {role: n[key] for label, n in (("theta", hip), ("phi", knee))
                 for role, key in ((f"{label}_hat", "e1"), (f"{label}_rate_hat", "e2"), (f"d_hat_{label}", "e3"))
                 if n[key] is not None}
    b.output("hip_out", "knee_out", "hip_cmd", "knee_cmd", pred_y_hip=hip["y_pred"], pred_y_knee="pred_y_knee",
             **estimates)
    return b.build()


def joint_programs(joint: JointGains, params: MpcParams, ts_s: float) -> tuple[Program, Program]:
    """One joint's law as two programs, for the observer and stability analyses: ``command``
    (inputs y and the references; outputs v and the estimates) and ``applied`` (inputs y, the
    applied v and what command carried over)."""
    o = Options.of(params, joint)
    progs = []
    for stage in ("command", "applied"):
        b = Builder(f"joint_{stage}")
        joint_constants(b, "", joint, ts_s)
        b.input("y", "angle")
        if stage == "command":
            joint_inputs(b, "", o)
        else:
            b.input("va", "acceleration")
            carried = carried_values(o)
            for name, fmt in carried:
                b.input(name, fmt)
        joint_state(b, "", o)
        if stage == "command":
            n = joint_command(b, "", "y", o)
            roles = {role: n[key] for role, key in (("hat", "e1"), ("rate_hat", "e2"), ("d_hat", "e3"))
                     if n[key] is not None}
            b.output(n["v"], *[n[k] for k, _ in carried_values(o, keys=True)], **roles)
        else:
            n = {k: name for (k, _), (name, _) in zip(carried_values(o, keys=True), carried)}
            n.setdefault("e3", None)
            if o.has_observer and not o.current:
                n["e1"], n["e2"], n["e3"] = predictor_estimates("", o)
            joint_applied(b, "", "y", "va", n, o)
            b.output("va")
        progs.append(b.build())
    return progs[0], progs[1]


def carried_values(o: Options, keys: bool = False) -> list[tuple[str, str]]:
    """Values command hands to applied: (key, format) with keys=True, else (input name, format)."""
    out = []
    if o.has_observer:
        out.append(("innov", "angle"))
        if o.current:
            out += [("e1", "angle"), ("e2", "rate")]
            if o.observer == "eso":
                out.append(("e3", "acceleration"))
    if o.reference_ff:
        out.append(("aff", "acceleration"))
    return out if keys else [(f"in_{k}", f) for k, f in out]
