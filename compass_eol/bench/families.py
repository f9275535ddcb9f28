"""``compass-eol bench accuracy``'s station part: one station config, calibrated end to end on the simulated fixture
against each reference family (the VN-100 on its ASCII protocol, the Xsens MTi on Xbus), unit by unit.

The two twins share the truth, the noise and the latency (sim/mti.py), so what differs is what the station
does with each: the wire, the SyncIn pairing, the driver. Target: each unit's static and dynamic heading RMSE
with the MTi within 10 % of the VN-100's (or within 0.01 deg, the third decimal the tables print).
"""

from __future__ import annotations

import json
import subprocess
import tempfile
from pathlib import Path

from compass_eol.common.shipped import resolve

from .load import _exe

FAMILIES = ("vn100", "mti")
TARGET = 1.10
#: The measurements compared.
MEASURED = ("static_heading_rmse", "dynamic_heading_rmse")


def _station(folder: Path, family: str) -> Path:
    text = resolve("sim", "compass_eol.stations").read_text(encoding="utf-8")
    path = folder / f"sim-{family}.toml"
    path.write_text(text.replace("[reference]\n", f'[reference]\nfamily = "{family}"\n', 1), encoding="utf-8")
    return path


def _unit(station: Path, seed: int, time_scale: float) -> dict[str, float]:
    """One unit's measured values (and its verdict) through ``compass-eol run``."""
    with tempfile.TemporaryDirectory(prefix="compass-eol-bench-families-") as d:
        subprocess.run([*_exe(), "run", "--station", str(station), "--recipe", "five_pose", "--time-scale",
                        str(time_scale), "--unit-seed", str(seed), "--data-dir", d], capture_output=True, timeout=900)
        records = list(Path(d).glob("*/*/record.json"))
        if not records:
            return {"verdict": "no record"}
        doc = json.loads(records[0].read_text(encoding="utf-8"))
    values = {m["name"]: m.get("value") for m in doc.get("measurements", [])}
    return {"verdict": doc.get("verdict"), **{k: values.get(k) for k in MEASURED}}


def compare(units: int = 3, time_scale: float = 20.0, progress=None) -> tuple[list[str], bool]:
    """The markdown lines of the comparison, and whether every unit held the target."""
    got: dict[str, dict[int, dict]] = {}
    with tempfile.TemporaryDirectory(prefix="compass-eol-bench-families-") as d:
        for family in FAMILIES:
            station = _station(Path(d), family)
            got[family] = {u: _unit(station, u, time_scale) for u in range(1, units + 1)}
            if progress:
                progress(f"reference {family}: {[got[family][u]['verdict'] for u in got[family]]}")
    lines = [f"\n**The station end to end, by reference family** (`stations/sim.toml`, `five_pose` at "
             f"{time_scale:g}x, unit seeds 1-{units}; target: the MTi's RMSE within 10 % of the VN-100's)\n",
             "| unit | verdict VN-100 / MTi | static VN-100 | static MTi | dynamic VN-100 | dynamic MTi | held |",
             "|---|---|---|---|---|---|---|"]
    ok = True
    for u in range(1, units + 1):
        vn, mti = got["vn100"][u], got["mti"][u]
        held = vn["verdict"] == mti["verdict"] == "PASS" and all(_within(vn[k], mti[k]) for k in MEASURED)
        ok &= held
        cells = [f"{x[k]:.3f}" if isinstance(x.get(k), float) else "-" for k in MEASURED for x in (vn, mti)]
        lines.append(f"| {u} | {vn['verdict']} / {mti['verdict']} | " + " | ".join(cells) + f" | "
                     f"{'yes' if held else 'NO'} |")
    return lines, ok


def _within(vn, mti) -> bool:
    return isinstance(vn, float) and isinstance(mti, float) and (mti <= TARGET * vn or abs(mti - vn) <= 0.01)
