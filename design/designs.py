"""The designs table: every controller's tuned knobs for one control period and drive timing.

A controller's parameters are its structure (``firmware/registry.py``: which model, observer,
saturation; the same at every period) plus its *design*: the knobs the design rule chooses for a
period Ts and a drive timing ``[drives] rpdo_apply`` (``tools/studies/tuning.py``,
docs/paper-notes.md, "The design rule"): the prediction horizon Np and the weights q and the
observer bandwidth ω_o of an MPC, the bandwidth ω_c of a PID. Designs are looked up here, never
carried from one period to another: a controller without a design for the run's (Ts, timing)
is refused in one line that says how to make one.

Two tables are read: the packaged ``design/designs.toml`` (the periods the rig ships: 2 ms
``next_sync``, the default; 10 ms ``ideal``, the paper's set-up; 2 ms ``ideal``, 10 ms ``next_sync``) and
the user's cache, ``$XDG_CACHE_HOME/exohil/designs.toml`` (``~/.cache`` by default), that
``exohil tune --save`` writes for any other period; the cache wins where both have an entry.
"""
from __future__ import annotations

import functools
import os
import tomllib
from importlib import resources
from pathlib import Path

import tomli_w

#: the horizon of the paper's Np = 5 at Ts = 10 ms (s), kept by the designs whose horizon scales
PREDICTION_HORIZON_S = 0.05
#: Np of the paper's literal designs at every period
PAPER_NP = 5
#: knobs of a design per parameter class (what the rule chooses; everything else is structure)
DESIGN_KEYS = {"MpcParams": ("horizon_np", "q_hip", "q_knee", "omega_o_rad_s"),
               "PidParams": ("bandwidth_rad_s",)}


class DesignMissing(ValueError):
    """No design of a controller for a period and timing (one line, with the command that makes one)."""


def period_key(ts_s: float, rpdo_apply: str) -> str:
    """The table key of a period and drive timing, e.g. ``"2ms next_sync"``."""
    return f"{1000 * ts_s:g}ms {rpdo_apply}"


def horizon_for(horizon: str, ts_s: float) -> int:
    """Np by a controller's horizon rule: ``scaled`` keeps the 50 ms prediction horizon,
    ``literal`` keeps the paper's Np = 5 whatever Ts is."""
    return PAPER_NP if horizon == "literal" else max(1, round(PREDICTION_HORIZON_S / ts_s))


def user_table_path() -> Path:
    """The user's designs cache (``exohil tune --save``)."""
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "exohil" / "designs.toml"


def _read(text: str, source: str) -> dict:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise DesignMissing(f"{source}: not valid TOML: {err}") from None
    return {key: dict(entries) for key, entries in data.items() if isinstance(entries, dict)}


@functools.lru_cache(maxsize=1)
def packaged_table() -> dict:
    """period key -> controller -> {knob: value, "source": how it was made}."""
    text = resources.files("exohil.design").joinpath("designs.toml").read_text(encoding="utf-8")
    return _read(text, "design/designs.toml")


def _user_table() -> dict:
    path = user_table_path()
    return _parsed(str(path), path.stat().st_mtime_ns) if path.is_file() else {}


@functools.lru_cache(maxsize=4)
def _parsed(path: str, mtime_ns: int) -> dict:
    """The user's table parsed once per version of the file (every run setup looks designs up)."""
    return _read(Path(path).read_text(encoding="utf-8"), path)


def lookup(name: str, ts_s: float, rpdo_apply: str) -> dict | None:
    """The design of controller ``name`` for (``ts_s``, ``rpdo_apply``): its knobs, or None.
    Where the design rule found no design at all, :class:`DesignMissing` with its reason."""
    key = period_key(ts_s, rpdo_apply)
    for table in (_user_table(), packaged_table()):
        entry = table.get(key, {}).get(name)
        if entry is not None:
            if "no_design" in entry:
                raise DesignMissing(f"controller {name} has no design for Ts = {1000 * ts_s:g} ms under "
                                    f"rpdo_apply = {rpdo_apply}: {entry['no_design']}")
            return {k: v for k, v in entry.items() if k != "source"}
    return None


def known_periods(name: str) -> list[str]:
    """Period keys with a design of ``name``, packaged or cached."""
    keys = {k for table in (packaged_table(), _user_table()) for k, entries in table.items() if name in entries}
    return sorted(keys, key=lambda k: (float(k.split("ms")[0]), k))


def missing(name: str, ts_s: float, rpdo_apply: str) -> DesignMissing:
    have = ", ".join(known_periods(name)) or "none"
    return DesignMissing(f"controller {name} has no design for Ts = {1000 * ts_s:g} ms under rpdo_apply = "
                         f"{rpdo_apply} (designs: {have}); make one with: exohil tune --controller {name} "
                         f"--scenario FILE --save")


def table_text(table: dict, header: str) -> str:
    """A designs table as TOML, one table per period key, one sub-table per controller."""
    return header + "\n" + tomli_w.dumps(table)


def save(path: Path, key: str, name: str, design: dict, source: str, header: str) -> None:
    """Add or replace one entry of the designs table at ``path`` (``design`` {"no_design": why}
    records that the rule found none)."""
    table = _read(path.read_text(encoding="utf-8"), str(path)) if path.is_file() else {}
    table.setdefault(key, {})[name] = {**design, "source": source}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(table_text(table, header), encoding="utf-8")
    packaged_table.cache_clear()
