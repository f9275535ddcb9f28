"""compass-eol bench fixture: sustained streaming over ptys and Modbus round trips, against `compass-eol sim`.

The simulator runs in its own process, as the real fixture's devices would;
this process runs the drivers. For each compass rate the unit streams and the
reference (SyncIn-triggered, every n-th edge for 100 Hz) streams for the
requested fixture time; every frame is checked: parser drops, sample-counter
gaps, SyncIn-count gaps.
"""

from __future__ import annotations

import asyncio
import dataclasses
import statistics
import time
from pathlib import Path

from compass_eol.fixture import plugins
from compass_eol.fixture.modbus.axis import ModbusAxis, ModbusLine
from compass_eol.fixture.protocol import eol_commands
from compass_eol.sim.endpoints import with_endpoints
from compass_eol.sim.process import for_station

from compass_eol.common.shipped import resolve
from compass_eol.stations.config import load_station

STATION = resolve("sim", "compass_eol.stations")
COMPASS_FRAME = 5 + eol_commands.SAMPLE_LEN


@dataclasses.dataclass
class StreamResult:
    rate_hz: int
    ref_hz: float
    fixture_s: float
    wall_s: float
    frames: int
    lost: int
    counter_gaps: int
    parser_drops: int
    ref_sentences: int
    ref_gaps: int
    ref_drops: int
    line_use: float

    @property
    def ok(self) -> bool:
        kept_pace = self.frames >= 0.99 * self.rate_hz * self.fixture_s
        return kept_pace and not (self.lost or self.counter_gaps or self.parser_drops or self.ref_gaps
                                  or self.ref_drops)


class SimProcess:
    """The simulated station ``station`` at ``time_scale``, in its own process, for the duration of a
    ``with`` (fixture/sim/process.py)."""

    def __init__(self, time_scale: float, station: Path = STATION):
        st = load_station(station)
        self._sim = for_station(st.fixture, st.sim, time_scale=time_scale)

    def __enter__(self):
        self.endpoints = self._sim.start()
        self.pid = self._sim.pid
        return self

    def __exit__(self, *exc):
        self._sim.stop()


def stream(rate_hz: int, fixture_s: float, time_scale: float, progress=print) -> StreamResult:
    st = load_station(STATION)
    with SimProcess(time_scale) as sp:
        cfg = with_endpoints(st.fixture, sp.endpoints)
        ref = plugins.open_reference(cfg.reference)
        comp = plugins.open_compass(cfg.compass)
        every = max(1, round(rate_hz / 100))
        with ref, comp:
            ref.configure_sync(every=every)
            comp.start_stream(rate_hz)
            t0 = time.monotonic()
            wall = fixture_s / time_scale
            counts: list[int] = []
            n = 0
            next_report = t0 + 10
            while time.monotonic() - t0 < wall:
                n += len(comp.read_samples(0.1))
                counts += [s.sync_count for s in ref.read_samples(0.0)]
                if time.monotonic() > next_report:
                    progress(f"  {rate_hz} Hz: {n} frames, {time.monotonic() - t0:.0f} of {wall:.0f} s")
                    next_report += 10
            comp.stop_stream()
            elapsed = time.monotonic() - t0
            time.sleep(0.2)
            n += len(comp.read_samples(0.1))
            counts += [s.sync_count for s in ref.read_samples(0.0)]
            ref_n = len(counts)
            ref_gaps = int(sum(b != a + every for a, b in zip(counts, counts[1:], strict=False)))
            cs = comp.stats()
            rs = ref.stats
    fx = elapsed * time_scale
    drops = cs["bad_checksum"] + cs["bad_length"] + cs["unknown_command"] + cs["malformed"]
    return StreamResult(rate_hz, rate_hz / every, fx, elapsed, n, cs["lost_samples"], cs["counter_gaps"], drops,
                        ref_n, ref_gaps, rs.bad_checksum + rs.malformed, COMPASS_FRAME * rate_hz * 10 / 115200)


def modbus_round_trips(n: int = 500) -> dict[str, list[float]]:
    st = load_station(STATION)
    out = {}
    with SimProcess(1.0) as sp:
        cfg = with_endpoints(st.fixture, sp.endpoints)

        async def go():
            for axis in ("azimuth", "pitch"):
                ac = cfg.axes[axis]
                line = ModbusLine(cfg.lines[ac.line])
                await line.connect()
                ax = ModbusAxis(ac, line)
                f = ax.profile.role("feedback_pos")
                times = []
                for _ in range(n):
                    t = time.perf_counter()
                    await ax._read(f)
                    times.append((time.perf_counter() - t) * 1000)
                line.close()
                out[f"{axis} ({cfg.lines[ac.line].transport.upper()}, {ax.profile.family})"] = times
        asyncio.run(go())
    return out


def run(fixture_s: float = 600.0, time_scale: float = 10.0, rates=(100, 200), progress=print) -> tuple[str, bool]:
    results = []
    for r in rates:
        progress(f"streaming {r} Hz for {fixture_s:g} fixture s at time scale {time_scale:g}")
        results.append(stream(r, fixture_s, time_scale, progress))
    progress("Modbus round trips")
    rt = modbus_round_trips()
    lines = [f"Compass raw stream plus VN-100 reference, both over pseudo-terminals, the simulator in its own "
             f"process (`compass-eol sim`), fixture time {time_scale:g}x the wall clock. A frame counts as lost "
             "if the sample counter skips; dropped if a parser rejected it.", "",
             "| compass | reference | fixture time | frames | lost | counter gaps | parser drops | ref sentences "
             "| ref gaps | ref drops | 115200-baud line use |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r.rate_hz} Hz | {r.ref_hz:g} Hz | {r.fixture_s:.0f} s | {r.frames} | {r.lost} | "
                     f"{r.counter_gaps} | {r.parser_drops} | {r.ref_sentences} | {r.ref_gaps} | {r.ref_drops} | "
                     f"{100 * r.line_use:.0f} % |")
    lines += [
        "",
        "Modbus read of the feedback position (one request, one reply) on loopback, 500 reads, "
        "the simulator's clock at 1x:",
        "",
        "| axis (line) | median | 95th percentile | max |",
        "|---|---|---|---|",
    ]
    for k, v in rt.items():
        q = statistics.quantiles(v, n=20)
        lines.append(f"| {k} | {statistics.median(v):.2f} ms | {q[-1]:.2f} ms | {max(v):.2f} ms |")
    ok = all(r.ok and r.fixture_s >= fixture_s * 0.99 for r in results)
    lines += ["", f"Requirement (zero lost or corrupted frames over >= {fixture_s:g} fixture s at each rate): "
              f"{'met' if ok else 'NOT met'}."]
    return "\n".join(lines), ok
