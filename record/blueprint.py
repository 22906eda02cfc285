"""The default layout of a run in the Rerun viewer."""
from __future__ import annotations

import rerun.blueprint as rrb

JOINT_PATHS = ("hip", "knee")


def joint_view(joint: str, root: str = "") -> rrb.Vertical:
    base = f"{root}/{joint}" if root else f"/{joint}"
    return rrb.Vertical(
        rrb.TimeSeriesView(origin=f"{base}/angle", name=f"{joint}: angle (deg)"),
        rrb.TimeSeriesView(origin=f"{base}/velocity", name=f"{joint}: rate (deg/s)"),
        rrb.TimeSeriesView(origin=f"{base}/error", name=f"{joint}: tracking error (deg)"),
        rrb.TimeSeriesView(origin=f"{base}/torque", name=f"{joint}: motor torque (N·m)"),
        rrb.TimeSeriesView(origin=f"{base}/disturbance", name=f"{joint}: human torque vs ESO estimate (N·m)"),
        name=joint,
    )


def run_blueprint() -> rrb.Blueprint:
    """One column per joint, the leg, timing, states and events."""
    return rrb.Blueprint(
        rrb.Horizontal(
            joint_view("hip"),
            joint_view("knee"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="/leg", name="leg (sagittal)"),
                rrb.TimeSeriesView(origin="/timing", name="timing (µs) and deadline misses"),
                rrb.TimeSeriesView(origin="/bus", name="bus: frames/s and load (%)"),
                rrb.TimeSeriesView(origin="/diagnostics", name="fixed-point saturations (sticky total)"),
                rrb.StateTimelineView(origin="/state", name="controller and drive states"),
                rrb.TextLogView(origin="/events", name="events"),
                name="run",
            ),
        ),
        collapse_panels=True,
    )


def comparison_blueprint(controllers: list[str]) -> rrb.Blueprint:
    """One tab per controller, each laid out like a run (for compare and step)."""
    return rrb.Blueprint(rrb.Tabs(*[rrb.Horizontal(joint_view("hip", f"/{c}"), joint_view("knee", f"/{c}"),
                                                   rrb.Spatial2DView(origin=f"/{c}/leg", name="leg"), name=c)
                                    for c in controllers]), collapse_panels=True)
