"""The station's log: phases and verdicts at INFO with serial and run id in a --log-file, journald
priorities under systemd, and a handler that follows stderr when a caller swaps it."""

from __future__ import annotations

import io
import logging
import re
import sys

import pytest

from compass_eol.operations import logs

from .helpers import ROOT, cli

pytestmark = pytest.mark.sim


@pytest.mark.slow
def test_a_run_logs_its_phases_and_verdict_with_serial_and_run_id(tmp_path):
    log_file = tmp_path / "logs" / "station.log"
    p = cli(
        "run",
        "--station",
        ROOT / "compass_eol" / "stations" / "sim.toml",
        "--recipe",
        ROOT / "compass_eol" / "recipes" / "quick.toml",
        "--time-scale",
        "20",
        "--serial",
        "SIM000001",
        "--data-dir",
        tmp_path / "d",
        "--log-file",
        log_file,
        "--log-level",
        "debug",
    )
    assert p.returncode == 0, p.stdout + p.stderr
    assert "SIM000001: PASS" in p.stdout                   # the operator's lines are unchanged
    text = log_file.read_text()
    # at DEBUG every device's traffic: the reference's commands and sample blocks, the compass's commands and
    # sample blocks, the drives' requests; and nothing of the plotting library the report draws with
    for device in (r"fixture\.reference: reference \(VN-100\) on \S+: \$VNWRG,32",
                   r"fixture\.reference: .*samples, SyncIn", r"fixture\.compass\.transport: ",
                   r"fixture\.compass\.driver: .*samples, counter", r"fixture\.modbus\.axis: "):
        assert re.search(rf" DEBUG {device}", text), device
    assert "matplotlib" not in text
    run_id = re.search(r"SIM000001 run ([0-9a-f-]{36}): PASS", text)
    assert run_id, text
    for phase in ("home", "calibration", "fit", "write-back", "verification"):
        assert re.search(rf" INFO stations\.\S+: SIM000001 run {run_id[1]}: .*{phase}", text), (phase, text)


def test_under_systemd_each_line_carries_its_syslog_priority(monkeypatch):
    monkeypatch.setenv("JOURNAL_STREAM", "8:1234")
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    try:
        logs.setup("info", None)
        logging.getLogger("compass_eol.stations.controller").warning("SN1 run x: ERROR in home")
        logging.getLogger("compass_eol.stations.controller").info("SN1 run x: PASS")
    finally:
        logs.setup(None, None)
    assert err.getvalue().splitlines() == ["<4>stations.controller: SN1 run x: ERROR in home",
                                           "<6>stations.controller: SN1 run x: PASS"]


def test_the_stderr_handler_follows_stderr_after_the_one_it_started_with_is_closed(monkeypatch, capsys):
    first = io.StringIO()
    monkeypatch.setattr(sys, "stderr", first)
    logs.setup(None, None)
    first.close()                                   # as pytest closes a finished test's capture
    later = io.StringIO()
    monkeypatch.setattr(sys, "stderr", later)
    logging.getLogger("compass_eol.fixture.modbus.axis").warning("pitch axis: no reply")
    assert later.getvalue() == "compass-eol: WARNING: fixture.modbus.axis: pitch axis: no reply\n"


def test_a_debug_log_keeps_a_plotting_librarys_chatter_out_and_its_warnings_in(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    try:
        logs.setup("debug", None)
        logging.getLogger("matplotlib.font_manager").debug("findfont: score(FontEntry(...)) = 10.05")
        logging.getLogger("matplotlib").warning("a glyph is missing from the font")
        logging.getLogger("compass_eol.fixture.reference").debug("VN-100: $VNYMR,...")
    finally:
        logs.setup(None, None)
    text = err.getvalue()
    assert "findfont" not in text and "glyph is missing" in text and "$VNYMR" in text, text


def test_the_line_a_refused_command_ends_on_is_in_its_log_file_too(tmp_path, capsys):
    """A log file that says nothing of why its command stopped is no help to the technician reading it."""
    from compass_eol.cli import entry
    log_file = tmp_path / "station.log"
    try:
        code = entry.main(["run", "--log-file", str(log_file), "--station", "sim", "--recipe",
                           str(tmp_path / "none.toml")])
    finally:
        logs.setup(None, None)
    err = capsys.readouterr().err
    assert code == 2 and err.count("no such recipe") == 1, err
    assert re.search(r" ERROR cli: error: \S+none\.toml: no such recipe", log_file.read_text()), log_file.read_text()
