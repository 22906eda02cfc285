"""Verdicts for CI: thresholds from a TOML file (``--check FILE``) checked against the result
document of ``rehearse`` (and ``analyse``), ``simulate``, ``compare`` or ``sweep`` (pure: no I/O but reading the
file). Layout and an example: docs/cli.md, "Checks in CI".

    [tracking]                 # every controller of the result; [tracking.NAME] for one of them
    hip_mu_deg = 0.3           # at most (mu, Me, sigma in degrees: eqs. 23-25)
    knee_at_limit_pct = 5      # cycles at the torque limit, at most (%)
    verdict = ["ok"]           # allowed verdicts
    [timing]                   # rehearse
    deadline_misses = 0
    compute_p99_us = 2000
    [bus]                      # rehearse
    load_worst_pct = 40
    [ending]                   # rehearse
    kind = "completed"
    faults = []                # the firmware's fault list, exactly
    [sweep]                    # sweep, per controller
    diverged_draws = 0

Each check is ``at most`` a number, ``one of`` a list of strings, ``equal to`` a string, or
``exactly`` a set of names. A check whose value the run did not measure (e.g. SYNC jitter in
lock-step) is an error, not a pass.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from exohil.tools.rig.errors import UserError

JOINTS = ("hip", "knee")
TRACKING = {f"{j}_{m}": (m, j) for j in JOINTS for m in ("mu_deg", "me_deg", "sigma_deg", "at_limit_pct")}
TRACKING_FIELD = {"mu_deg": "mu_deg", "me_deg": "Me_deg", "sigma_deg": "sigma_deg", "at_limit_pct": "at_limit_pct"}
TIMING = {"deadline_misses": ("deadline_misses",), "compute_p99_us": ("compute_us", "p99"),
          "feedback_latency_p99_us": ("feedback_latency_us", "p99"), "sync_jitter_p99_us": ("sync_jitter_us", "p99"),
          "late_feedback_frames": ("late_feedback_frames",), "rejected_samples": ("rejected_samples",),
          # real time (docs/timing.md): the loop's own figures, overruns with their real lateness
          "sync_lateness_p999_us": ("timing", "sync_lateness_us", "p99.9"),
          "sync_lateness_max_us": ("timing", "sync_lateness_us", "max"),
          "longest_stall_us": ("timing", "longest_stall_us"), "overruns": ("timing", "overruns"),
          "missed_cycles": ("timing", "misses", "total"), "longest_miss_run": ("timing", "misses", "longest_run"),
          "recording_dropped": ("timing", "recording_dropped")}
BUS = {"load_worst_pct": ("from_log", "load_worst_pct"), "load_nominal_pct": ("from_log", "load_nominal_pct"),
       "undecodable_frames": ("undecodable_frames",)}
SWEEP = {"diverged_draws": "diverged", "transient_draws": "transient", "chattering_draws": "chattering", "hip_mu_worst_deg": "hip_mu_worst_deg",
         "knee_mu_worst_deg": "knee_mu_worst_deg", "saturating_draws": "saturating_draws"}
SECTIONS = {"rehearse": ("tracking", "timing", "bus", "ending"), "analyse": ("tracking", "timing", "bus", "ending"),
            "simulate": ("tracking",),
            "compare": ("tracking",), "sweep": ("sweep",)}


@dataclass(frozen=True)
class Outcome:
    name: str                  # e.g. "tracking.eso_mpc.hip_mu_deg"
    value: object              # what the run gave (None: not measured)
    bound: object              # the threshold
    relation: str              # "at most", "one of", "equal to", "exactly"
    passed: bool
    error: str = ""            # why it could not be evaluated

    @property
    def status(self) -> str:
        return "pass" if self.passed else ("ERROR" if self.error else "FAIL")


def load_checks(path: str, command: str) -> dict:
    """The checks file, validated against what ``command`` can check (one-line errors)."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"--check {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise UserError(f"--check {path}: cannot read: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise UserError(f"--check {path}: not valid TOML: {err}") from None
    allowed = SECTIONS[command]
    for section, table in data.items():
        if section not in allowed:
            raise UserError(f"--check {path}: [{section}]: not a check of exohil {command}; expected "
                            f"{', '.join(f'[{s}]' for s in allowed)}")
        if not isinstance(table, dict):
            raise UserError(f"--check {path}: {section} = {table!r}: expected a table [{section}]")
        keys = _keys(section)
        for key, value in table.items():
            if section in ("tracking", "sweep") and isinstance(value, dict):
                for sub_key, sub_value in value.items():
                    _validate(path, f"{section}.{key}", sub_key, sub_value, keys)
            else:
                _validate(path, section, key, value, keys)
    return data


def _keys(section: str) -> dict[str, str]:
    """key -> the kind of bound it takes: "number", "strings", "string", "names"."""
    if section == "tracking":
        return {**{k: "number" for k in TRACKING}, "verdict": "strings"}
    if section == "timing":
        return {k: "number" for k in TIMING}
    if section == "bus":
        return {k: "number" for k in BUS}
    if section == "ending":
        return {"kind": "string", "faults": "names"}
    return {k: "number" for k in SWEEP}


def _validate(path: str, section: str, key: str, value, keys: dict) -> None:
    if key not in keys:
        raise UserError(f"--check {path}: [{section}] {key}: unknown check; expected one of {', '.join(keys)}")
    kind = keys[key]
    ok = {"number": isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value),
          "string": isinstance(value, str),
          "strings": isinstance(value, list) and all(isinstance(v, str) for v in value),
          "names": isinstance(value, list) and all(isinstance(v, str) for v in value)}[kind]
    if not ok:
        expected = {"number": "a finite number (the largest value that passes)", "string": "a string",
                    "strings": "a list of strings", "names": "a list of names"}[kind]
        raise UserError(f"--check {path}: [{section}] {key} = {value!r}: expected {expected}")


def evaluate(checks: dict, command: str, result: dict) -> list[Outcome]:
    """Every check of ``checks`` against ``result`` (the command's JSON document)."""
    out = []
    for section, table in checks.items():
        if section == "tracking":
            out += _per_controller(section, table, _tracking_rows(command, result), _tracking_value)
        elif section == "sweep":
            out += _per_controller(section, table, result.get("controllers", {}),
                                   lambda row, key: row.get(SWEEP[key]))
        elif section == "timing":
            fw = result.get("firmware", {})
            out += [_bound(f"timing.{k}", _dig(fw, TIMING[k]), v) for k, v in table.items()]
        elif section == "bus":
            out += [_bound(f"bus.{k}", _dig(result.get("bus", {}), BUS[k]), v) for k, v in table.items()]
        elif section == "ending":
            for key, bound in table.items():
                if key == "kind":
                    got = result.get("ending", {}).get("kind")
                    out.append(Outcome("ending.kind", got, bound, "equal to", got == bound))
                else:
                    got = sorted(result.get("firmware", {}).get("fault_list", []))
                    out.append(Outcome("ending.faults", got, sorted(bound), "exactly", got == sorted(bound)))
    return out


def _tracking_rows(command: str, result: dict) -> dict:
    if command == "simulate":
        return {result["controller"]: result["metrics"]}
    return result.get("controllers", {})


def _tracking_value(row: dict, key: str):
    if key == "verdict":
        return row.get("verdict")
    metric, joint = TRACKING[key]
    return row.get(joint, {}).get(TRACKING_FIELD[metric])


def _per_controller(section: str, table: dict, rows: dict, value_of) -> list[Outcome]:
    general = {k: v for k, v in table.items() if not isinstance(v, dict)}
    out = []
    for name, row in rows.items():
        for key, bound in {**general, **table.get(name, {})}.items():
            out.append(_bound(f"{section}.{name}.{key}", value_of(row, key), bound))
    for name in (k for k, v in table.items() if isinstance(v, dict) and k not in rows):
        out.append(Outcome(f"{section}.{name}", None, "a controller of this run", "one of", False,
                           error=f"no controller {name!r} in this run; it has {', '.join(rows) or 'none'}"))
    return out


def _dig(doc: dict, path: tuple):
    for key in path:
        doc = doc.get(key) if isinstance(doc, dict) else None
    return doc


def _bound(name: str, value, bound) -> Outcome:
    if isinstance(bound, list):
        return Outcome(name, value, bound, "one of", value in bound)
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return Outcome(name, value, bound, "at most", False, error="not measured in this run")
    return Outcome(name, value, bound, "at most", value <= bound)


def table(outcomes: list[Outcome]) -> str:
    """The checks as a table: name, value, bound, result."""
    def show(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)
    width = max([len(o.name) for o in outcomes] + [5])
    lines = [f"{'check':<{width}}  {'value':>12}  {'bound':<22} result"]
    for o in outcomes:
        bound = f"{o.relation} {show(o.bound)}"
        lines.append(f"{o.name:<{width}}  {show(o.value):>12}  {bound:<22} {o.status}"
                     + (f" ({o.error})" if o.error else ""))
    passed = sum(o.passed for o in outcomes)
    lines.append(f"{passed} of {len(outcomes)} checks pass")
    return "\n".join(lines)


def to_dict(outcomes: list[Outcome]) -> list[dict]:
    return [{"name": o.name, "value": o.value, "bound": o.bound, "relation": o.relation, "status": o.status,
             **({"error": o.error} if o.error else {})} for o in outcomes]
