"""A stop is a stop: SIGINT, SIGTERM and SIGHUP at any moment of a two-unit `run --loop` (the phases,
the record, the prompt, between units, before the first unit) finish or abort the unit in progress
with the fixture safe, start no other unit, and say so in the tally, the output and the exit status (4).

The points are the loop's own output events (its progress lines and its prompts, read as they come),
not wall times; the signals are real ones, sent to the real command; the fixture is read back over its
own Modbus wires after every stop.
"""

from __future__ import annotations

import json
import os
import re
import selectors
import signal
import subprocess
import time

import pytest

from compass_eol.cli.run import PROMPT

from .helpers import CMD, QUICK, ROOT, STATION, fixture_state, sim_process_at

pytestmark = pytest.mark.sim

#: Two units hold every region a loop has (before, in and after a unit, its record, the prompt between
#: units); each point runs a loop from its start, so a third unit would only lengthen every point.
UNITS = 2
#: Points per signal. The three signals reach one handler (common/stop.py's StopRequest), so the points are
#: spread over the loop's events with the signals taken in turn: every region gets a signal, and each signal
#: meets regions of every kind, without the cross product (14 per signal cost 300 CPU-seconds a suite).
POINTS = 8
SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
TALLY = re.compile(r"(\d+) unit\(s\): ")


@pytest.fixture(scope="module")
def sim_ep(tmp_path_factory):
    """`compass-eol sim` in its own process for the whole module: each loop connects to it by its
    endpoints, and the test reads its axes back as any Modbus master would."""
    yield from sim_process_at(tmp_path_factory.mktemp("stopsim") / "ep.json", "--time-scale", "40")


class Loop:
    """`run --loop` as a process: its stdout and stderr read as events (a progress or verdict line, or a
    prompt), each prompt answered with Enter until UNITS units have been asked for, then `q`."""

    def __init__(self, ep, data_dir):
        self.p = subprocess.Popen(CMD + ["run", "--station", str(STATION), "--recipe", str(QUICK), "--loop",
                                         "--endpoints", str(ep), "--data-dir", str(data_dir)],
                                  cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE)
        self.sel = selectors.DefaultSelector()
        for f in (self.p.stdout, self.p.stderr):
            os.set_blocking(f.fileno(), False)
            self.sel.register(f, selectors.EVENT_READ)
        self.text = {self.p.stdout: "", self.p.stderr: ""}
        self.seen = {self.p.stdout: 0, self.p.stderr: 0}
        self.events: list[str] = []
        self.asked = 0

    def events_until_end(self, stop_at: int | None = None, sig=None, timeout_s: float = 300.0):
        """Read to the end; at event ``stop_at`` send ``sig``. Returns (exit status, stdout, stderr)."""
        deadline = time.monotonic() + timeout_s
        open_streams = 2
        while open_streams:
            assert time.monotonic() < deadline, f"no end after {timeout_s} s: {self.events[-3:]}"
            for key, _ in self.sel.select(timeout=1.0):
                chunk = os.read(key.fileobj.fileno(), 65536).decode(errors="replace")
                if not chunk:
                    self.sel.unregister(key.fileobj)
                    open_streams -= 1
                    continue
                self.text[key.fileobj] += chunk
                for ev in self._new_events(key.fileobj):
                    if stop_at is not None and len(self.events) == stop_at:
                        self.p.send_signal(sig)
                    self.events.append(ev)
                    if ev == PROMPT:
                        self._answer()
        self.p.wait(timeout=30)
        return self.p.returncode, self.text[self.p.stdout], self.text[self.p.stderr]

    def _new_events(self, stream):
        """Whole lines since last time, and a prompt (which ends without a newline) as an event of its own."""
        text = self.text[stream]
        out = []
        while True:
            rest = text[self.seen[stream]:]
            nl, pr = rest.find("\n"), rest.find(PROMPT)
            if pr != -1 and (nl == -1 or pr < nl):
                self.seen[stream] += pr + len(PROMPT)
                out.append(PROMPT)
            elif nl != -1:
                line = rest[:nl].strip()
                self.seen[stream] += nl + 1
                if line:
                    out.append(line)
            else:
                return out

    def _answer(self):
        self.asked += 1
        try:
            self.p.stdin.write(b"\n" if self.asked <= UNITS else b"q\n")
            self.p.stdin.flush()
        except BrokenPipeError:
            pass                        # it has stopped: the prompt's answer is not needed


@pytest.fixture(scope="module")
def whole_loop(sim_ep, tmp_path_factory) -> list[str]:
    """A loop of UNITS units with no signal: its events (and it ends PASS, exit 0)."""
    loop = Loop(sim_ep, tmp_path_factory.mktemp("whole"))
    code, out, err = loop.events_until_end()
    assert code == 0 and f"{UNITS} unit(s): PASS {UNITS}" in out, out + err
    return loop.events


def _points(n_events: int) -> list[int]:
    """POINTS event indices per signal spread over the whole loop, the three signals taken in turn, so that
    every region of the loop (the prompt, self-check, each phase, the record, the report, between units) gets
    a signal: of a two-unit quick loop's 76 events, one every three."""
    total = POINTS * len(SIGNALS)
    return [k * (n_events - 1) // (total - 1) for k in range(total)]


@pytest.mark.parametrize("k", range(POINTS * len(SIGNALS)))
@pytest.mark.slow
def test_a_signal_at_any_point_of_a_loop_stops_it_with_the_fixture_safe(tmp_path, sim_ep, whole_loop, k):
    sig = SIGNALS[k % len(SIGNALS)]
    at = _points(len(whole_loop) - 1)[k]    # not the tally: the command may be gone before a signal then
    where = whole_loop[at]
    units_begun = sum(1 for e in whole_loop[:at + 1] if e == PROMPT)
    loop = Loop(sim_ep, tmp_path / "d")
    code, out, err = loop.events_until_end(stop_at=at, sig=sig)
    assert "Traceback" not in out + err, err
    assert code == 4, (where, code, out, err)
    assert f"stopped: {sig.name} received" in out + err, (where, out)   # the tally, or after it (the last event)
    (units,) = map(int, TALLY.findall(out))
    assert units <= units_begun, (where, units, out)                   # no unit begun after the stop
    records = [json.loads(p.read_text()) for p in (tmp_path / "d").glob("SIM*/*/record.json")]
    records.sort(key=lambda r: r["started_utc"])
    assert len(records) <= units and all(r["verdict"] in ("PASS", "ABORTED") for r in records), (where, out)
    if where.startswith("[") and len(records) == units_begun:         # a unit's phases or its record phase
        last, phase = records[-1], where.split("] ", 1)[1].split(":")[0]
        aborted = last["verdict"] == "ABORTED" and last["reason"] == f"{sig.name} received"
        noted = last["verdict"] == "PASS" and any(f"{sig.name} received" in p for p in last["problems"])
        # in the phases it aborts the unit; once the safe state began (the record phase, or the end of the
        # verification that the signal met) the unit is finished and its record notes the request
        assert aborted or (noted and phase in ("verification", "record")), (where, last["verdict"], last["reason"])
    state = fixture_state(sim_ep)
    assert not any(s.moving for s in state.values()), (where, state)
    assert abs(state["pitch"].position_deg) < 0.05 and abs(state["roll"].position_deg) < 0.05, (where, state)


def test_a_signal_before_the_first_unit_is_exit_4_and_leaves_no_simulator_behind(tmp_path):
    """The built-in simulator starting in its own process: a SIGTERM while it starts ends the command
    with exit 4, no traceback, and the simulator's temporary folder removed."""
    own_tmp = tmp_path / "tmp"             # the command's own temporary folder: other tests' simulators are elsewhere
    own_tmp.mkdir()
    p = subprocess.Popen(CMD + ["run", "--station", str(STATION), "--recipe", str(QUICK), "--data-dir",
                                str(tmp_path / "d")], cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "TMPDIR": str(own_tmp)})
    _wait_for_child(p.pid)                  # the simulator's process exists: it is starting
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 4 and "Traceback" not in err, err
    assert "stopped: SIGTERM received" in err and not (tmp_path / "d").exists(), err
    assert not list(own_tmp.iterdir()), list(own_tmp.iterdir())


def _wait_for_child(pid: int, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/task/{pid}/children") as f:
                if f.read().split():
                    return
        except FileNotFoundError:
            pass
        time.sleep(0.01)
    raise AssertionError("the simulator's process never started")


@pytest.mark.slow
def test_a_closed_terminal_stops_the_loop_with_exit_4(tmp_path, sim_ep):
    """The operator's terminal closes (its SIGHUP went to a shell that ignores it): reads and writes on it
    fail with EIO. The unit in progress is finished and stored, no other starts, exit 4, no traceback."""
    import pty
    master, slave = pty.openpty()
    p = subprocess.Popen(CMD + ["run", "--station", str(STATION), "--recipe", str(QUICK), "--loop", "--endpoints",
                                str(sim_ep), "--data-dir", str(tmp_path / "d")], cwd=ROOT, stdin=slave,
                         stdout=slave, stderr=subprocess.PIPE, text=True, start_new_session=True)
    os.close(slave)
    os.write(master, b"\n\n\n")                      # three units asked for at once
    for line in p.stderr:
        if "] calibration: pose 2" in line:
            os.close(master)                         # the terminal is gone
            break
    err = p.stderr.read()
    p.wait(timeout=120)
    assert p.returncode == 4 and "Traceback" not in err and "Input/output error" not in err, err
    records = list((tmp_path / "d").glob("SIM*/*/record.json"))
    assert len(records) == 1, records                # the unit in progress, and no other
    state = fixture_state(sim_ep)
    assert not any(s.moving for s in state.values())


def test_an_input_fifo_nobody_writes_is_one_line_not_a_wait_for_ever(tmp_path, monkeypatch, capsys):
    from compass_eol.cli import main
    from compass_eol.common import fileio
    monkeypatch.setattr(fileio, "FIFO_WRITER_S", 0.5)
    fifo = tmp_path / "in.csv"
    os.mkfifo(fifo)
    assert main(["fit", str(fifo), "--method", "dynamic", "-o", str(tmp_path / "p.json")]) == 2
    assert f"{fifo}: empty file" in capsys.readouterr().err
    assert main(["doctor", "--station", str(STATION), "--endpoints", str(fifo)]) == 2
    assert "FIFO" in capsys.readouterr().err and not (tmp_path / "p.json").exists()
