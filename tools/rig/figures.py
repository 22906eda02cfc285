"""Static figures (matplotlib, PNG): the paper's Figs 4–7 and a bar chart of Table 2, as measured."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def step_figure(traces: dict, path: Path) -> Path:
    """Fig. 4: the hip step and each controller's response; with rows ``name:shaped`` a second
    panel: every controller on the same shaped reference."""
    plt = _plt()
    shaped = {n.split(":")[0]: tr for n, tr in traces.items() if n.endswith(":shaped")}
    designed = {n: tr for n, tr in traces.items() if not n.endswith(":shaped")}
    panels = [("as designed (the true step; eso_mpc shapes it itself)", designed)]
    if shaped:
        panels.append(("the same shaped step for every controller", shaped))
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 4.5 * len(panels)), dpi=110, sharex=True, squeeze=False)
    for ax, (title, group) in zip(axes[:, 0], panels):
        first = next(iter(group.values()))
        ax.plot(first.t_s, np.degrees(first.reference_rad[:, 0]), "k-", lw=2, label="reference")
        for name, tr in group.items():
            ax.plot(tr.t_s, np.degrees(tr.true_rad[:, 0]), lw=1.2, label=name)
        ax.set(ylabel="hip flexion (deg)", title=f"Hip step 5° → 37° (paper Fig. 4), {title}", ylim=(-10, 60))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def tracking_figures(traces: dict, out: Path) -> list[Path]:
    """Figs 5 and 6 (hip, knee tracking of every controller) and Fig. 7 (control torques)."""
    plt = _plt()
    paths = []
    for i, (joint, fig_no) in enumerate((("hip", 5), ("knee", 6))):
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), dpi=110, sharex=True,
                                          gridspec_kw={"height_ratios": [2, 1]})
        first = next(iter(traces.values()))
        top.plot(first.t_s, np.degrees(first.reference_rad[:, i]), "k-", lw=2, label="reference")
        for name, tr in traces.items():
            top.plot(tr.t_s, np.degrees(tr.true_rad[:, i]), lw=1, label=name)
            bottom.plot(tr.t_s, np.degrees(tr.reference_rad[:, i] - tr.true_rad[:, i]), lw=0.8, label=name)
        top.set(ylabel=f"{joint} flexion (deg)", title=f"{joint.capitalize()} tracking (paper Fig. {fig_no}), as measured")
        bottom.set(xlabel="time (s)", ylabel="error (deg)")
        for a in (top, bottom):
            a.grid(alpha=0.3)
        top.legend(fontsize=7, ncol=4)
        fig.tight_layout()
        p = out / f"fig{fig_no}_{joint}_tracking.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), dpi=110, sharex=True)
    for i, (joint, ax) in enumerate(zip(("hip", "knee"), axes)):
        for name, tr in traces.items():
            ax.plot(tr.t_s, tr.applied_nm[:, i], lw=0.8, label=name)
        ax.set(ylabel=f"{joint} torque (N·m)")
        ax.grid(alpha=0.3)
    axes[0].set_title("Motor torques (paper Fig. 7 shows its scheme only), as measured")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(fontsize=7, ncol=3)
    fig.tight_layout()
    p = out / "fig7_torques.png"
    fig.savefig(p)
    plt.close(fig)
    return paths + [p]


def table2_figure(controllers: dict, path: Path, scenario: str = "the default scenario") -> Path:
    """Bar chart of Me, μ, σ per joint and controller (Table 2 layout)."""
    plt = _plt()
    names = list(controllers)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
    width = 0.27
    for ax, joint in zip(axes, ("hip", "knee")):
        x = np.arange(len(names))
        for n, (key, label) in enumerate((("Me_deg", "Me"), ("mu_deg", "μ"), ("sigma_deg", "σ"))):
            ax.bar(x + (n - 1) * width, [controllers[c][joint][key] for c in names], width, label=label)
        ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
        ax.set(title=f"{joint}: tracking error (deg)", yscale="log")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    fig.suptitle(f"Table 2 as measured on {scenario} (log scale)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def fixed_vs_float_figure(traces: dict, pairs: dict[str, str], path: Path) -> Path:
    """The fixed-point runs against their float runs: applied-torque and joint-angle
    differences over time (``pairs``: float name -> fixed-point name)."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), dpi=110, sharex=True)
    for float_name, fixed_name in pairs.items():
        a, b = traces[float_name], traces[fixed_name]
        for i, joint in enumerate(("hip", "knee")):
            axes[0].plot(a.t_s, b.applied_nm[:, i] - a.applied_nm[:, i], lw=0.8, label=f"{float_name} {joint}")
            axes[1].plot(a.t_s, 1e3 * np.degrees(b.true_rad[:, i] - a.true_rad[:, i]), lw=0.8,
                         label=f"{float_name} {joint}")
    axes[0].set(ylabel="torque, fixed − float (N·m)",
                title="Fixed-point integer model against float64, same scenario and seed")
    axes[1].set(xlabel="time (s)", ylabel="joint angle, fixed − float (mdeg)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def lateness_histogram_figure(histograms: dict, ts_s: float, path: Path) -> Path:
    """A real-time run's SYNC lateness histogram (``docs/timing.md``): ``histograms`` maps a
    label to the ``lateness_histogram`` of firmware.json (bins' upper edges in µs, counts)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    for label, hist in histograms.items():
        if hist.get("count"):
            ax.step([e / 1000 for e in hist["upper_edge_us"]], hist["count"], where="post", label=label)
    ax.axvline(ts_s * 1000, color="grey", ls="--", lw=1, label=f"one period ({ts_s * 1000:g} ms)")
    ax.axvline(0.8 * ts_s * 1000, color="grey", ls=":", lw=1, label="feedback window (0.8·Ts)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("SYNC lateness after its slot (ms; upper edge of each bin)")
    ax.set_ylabel("SYNCs")
    ax.set_title("real time: how late each SYNC left")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def budget_figure(budgets: dict, bare_cycle_us: float | None, path: Path) -> Path:
    """The per-cycle budget (``exohil bench``): one horizontal bar per process (``budgets``:
    role -> ``budget_us`` of record/stage_budget.py), its stages' medians stacked in µs, the
    bare loop's cycle as a line. The stages' medians need not add up to the cycle's median
    (that is the mean's property); the cycle's median is marked on each bar."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 1.2 + 0.9 * len(budgets)), dpi=110)
    colours = plt.get_cmap("tab20")
    stage_colour: dict[str, object] = {}
    for row, (role, budget) in enumerate(budgets.items()):
        left = 0.0
        for stage, figures in budget["stages_us"].items():
            colour = stage_colour.setdefault(stage, colours(len(stage_colour) % 20))
            ax.barh(row, figures["median"], left=left, color=colour, edgecolor="white", label=stage)
            left += figures["median"]
        ax.plot([budget["cycle_us"]["median"]] * 2, [row - 0.4, row + 0.4], color="black", lw=2)
    if bare_cycle_us:
        ax.axvline(bare_cycle_us, color="grey", ls="--", lw=1, label=f"bare loop's cycle ({bare_cycle_us:.0f} µs)")
    ax.set_yticks(range(len(budgets)), list(budgets))
    ax.invert_yaxis()
    ax.set_xlabel("µs per lock-step cycle (median of each stage; black: the cycle's median)")
    ax.set_title("where a lock-step cycle goes, process by process")
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    ax.legend(unique.values(), unique.keys(), fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.25))
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path
