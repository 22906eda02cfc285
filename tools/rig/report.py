"""Tables of results as the rig prints them (pure: numbers in, text out)."""
from __future__ import annotations

from exohil.model.reference import JOINTS


def table2(rows: dict[str, dict]) -> str:
    """Per-controller Me, μ, σ (deg) of hip and knee in the layout of the paper's Table 2."""
    head = f"{'controller':<22}" + "".join(f"| {j:^26} " for j in JOINTS)
    sub = f"{'':<22}" + "".join(f"| {'Me':>8}{'mu':>9}{'sigma':>9} " for _ in JOINTS)
    lines = [head, sub, "-" * len(sub)]
    for name, m in rows.items():
        lines.append(f"{name:<22}" + "".join(
            f"| {m[j]['Me_deg']:8.4f}{m[j]['mu_deg']:9.4f}{m[j]['sigma_deg']:9.4f} " for j in JOINTS))
    return "\n".join(lines) + "\n(degrees; Me = max |e| eq. 23, mu = mean |e| eq. 24, sigma eq. 25)"
