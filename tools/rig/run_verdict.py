"""A run's verdict and its figures against their yardsticks (pure: a metrics document in, lines
and a verdict out): tracking against the bounds of ``model.metrics.classify_run``, timing
against the control period, and how the run ended."""
from __future__ import annotations

from exohil.model.metrics import CHATTER_CUTOFF_HZ, CHATTER_RMS_PCT, DIVERGED_ERROR_DEG, SATURATED_PCT

#: the ending of a run whose processes were not started by exohil (no exit codes seen)
BY_HAND = "unknown (a run by hand: no exit codes)"


def run_verdict(result: dict) -> dict:
    """``overall``: the ending's kind if the run did not complete, else the tracking verdict
    (ok, chattering, transient, diverged), with ``, timing over the period`` when the
    firmware's compute p99 (or, in real time, its SYNC lateness p99 or a missed deadline) is
    beyond the period; ``tracking``, ``timing_ok``, ``ending``."""
    ending = (result.get("ending") or {}).get("kind", BY_HAND)
    controllers = result.get("controllers") or {}
    tracking = next(iter(controllers.values()))["verdict"] if controllers else None
    timing_ok = _timing_ok(result)
    state = (result.get("firmware") or {}).get("state")
    if ending not in ("completed", BY_HAND):
        overall = ending
    elif ending == BY_HAND and state not in (None, "DONE"):
        overall = f"the firmware ended in {state}"
    elif tracking is None:
        overall = "no tracking figures (no plant trace)"
    else:
        overall = tracking + ("" if timing_ok in (True, None) else ", timing over the period")
    return {"overall": overall, "tracking": tracking, "timing_ok": timing_ok, "ending": ending}


def _timing_ok(result: dict) -> bool | None:
    fw, ts_us = result.get("firmware") or {}, 1e6 * result["ts_s"]
    p99 = (fw.get("compute_us") or {}).get("p99")
    if p99 is None:
        return None
    late = ((fw.get("timing") or {}).get("sync_lateness_us") or {}).get("p99", 0.0)
    return p99 < ts_us and late < ts_us and not (fw.get("realtime") and fw.get("deadline_misses"))


def verdict_lines(result: dict) -> list[str]:
    """The verdict, then tracking and timing, each beside its yardstick (for the summary)."""
    v = result.get("verdict") or run_verdict(result)
    lines = [f"verdict: {v['overall']}"]
    for name, m in (result.get("controllers") or {}).items():
        joints = "; ".join(
            f"{j} max |e| {m[j]['Me_deg']:.2f}°, {m[j]['at_limit_pct']:.1f} % at a limit, ripple "
            f"{m[j]['hf_rms_pct']:.1f} %" for j in ("hip", "knee"))
        lines.append(f"  tracking ({name}): {m['verdict']}: {joints} (bounds: |e| {DIVERGED_ERROR_DEG:g}°, "
                     f"{SATURATED_PCT:g} % of cycles at a limit, ripple above {CHATTER_CUTOFF_HZ:g} Hz "
                     f"{CHATTER_RMS_PCT:g} % of the limit)")
    fw, ts_us = result.get("firmware") or {}, 1e6 * result["ts_s"]
    ct = fw.get("compute_us") or {}
    if ct.get("p99") is not None:
        line = (f"  timing: compute p99 {ct['p99']:.0f} µs = {100 * ct['p99'] / ts_us:.0f} % of the "
                f"{ts_us / 1000:g} ms period, max {ct['max']:.0f} µs")
        late = (fw.get("timing") or {}).get("sync_lateness_us")
        if late:
            line += (f"; SYNC lateness p99 {late['p99']:.0f} µs = {100 * late['p99'] / ts_us:.0f} % of it; "
                     f"{fw.get('deadline_misses', 0)} deadline misses")
        lines.append(line + ("" if v["timing_ok"] in (True, None) else " (over the period)"))
    return lines
