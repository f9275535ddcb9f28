"""Outputs and inputs as a Unix tool has them: ``-`` is stdout or stdin, a pipe or a device is written
and never replaced, a symlink stays a symlink, a device is refused as an input at once."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import threading

import pytest

from compass_eol.common.fileio import InputError, atomic_write_text, input_file, read_text
from compass_eol.results.store import SqliteStore

from .helpers import ROOT, cli, make_record


def _exe() -> list[str]:
    exe = os.path.join(os.path.dirname(sys.executable), "compass-eol")
    return [exe] if os.path.exists(exe) else [sys.executable, "-m", "compass_eol"]


def test_export_to_stdout_feeds_a_pipe_that_closes_early(tmp_path):
    db = tmp_path / "r.sqlite"
    s = SqliteStore(db)
    for i in range(40):
        s.save(make_record(i + 1, f"SN{i:03d}", "PASS"))
    s.close()
    p = subprocess.run(" ".join([*_exe(), "results", "--store", str(db), "export", "--csv", "-", "|", "head", "-1"]),
                       shell=True, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0 and p.stdout.startswith("run_id,serial,model"), p.stderr
    assert p.stdout.count("\n") == 1 and "Traceback" not in p.stderr


@pytest.mark.sim
@pytest.mark.slow
def test_a_run_whose_stdout_reader_takes_one_line_keeps_the_units_verdict(tmp_path):
    """`run | head -1`: the reader goes once it has the verdict line; the unit was filed, so the exit
    status is still its verdict (PASS, 0), not a stop."""
    p = subprocess.Popen([*_exe(), "run", "--station", str(ROOT / "compass_eol" / "stations" / "sim.toml"),
                          "--recipe", str(ROOT / "compass_eol" / "recipes" / "quick.toml"), "--data-dir",
                          str(tmp_path / "d"), "--time-scale", "40"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, cwd=ROOT)
    first = p.stdout.readline().decode()
    p.stdout.close()                                # the reader has gone: every later write is EPIPE
    err = p.stderr.read().decode()
    p.wait(timeout=120)
    assert first.startswith("SIM000001: PASS"), (first, err)
    assert p.returncode == 0 and "Traceback" not in err and "stopped" not in err, (p.returncode, err)
    assert len(list((tmp_path / "d").glob("SIM*/*/record.json"))) == 1


@pytest.mark.sim
@pytest.mark.slow
def test_a_run_whose_stdout_is_full_says_so_and_keeps_the_units_verdict(tmp_path):
    """`run > /dev/full`: the verdict line cannot be written; the unit was filed, so stderr says stdout
    could not be written, in one line, and the exit status is still the verdict's (PASS, 0)."""
    with open("/dev/full", "w") as full:
        p = subprocess.run([*_exe(), "run", "--station", str(ROOT / "compass_eol" / "stations" / "sim.toml"),
                            "--recipe", str(ROOT / "compass_eol" / "recipes" / "quick.toml"), "--data-dir",
                            str(tmp_path / "d"), "--time-scale", "40"], stdout=full, stderr=subprocess.PIPE,
                           text=True, cwd=ROOT, timeout=300)
    said = [ln for ln in p.stderr.splitlines() if "stdout" in ln]
    assert p.returncode == 0 and "Traceback" not in p.stderr, (p.returncode, p.stderr)
    assert len(said) == 1 and "stdout: cannot write" in said[0] and "records are stored" in said[0], p.stderr
    assert len(list((tmp_path / "d").glob("SIM*/*/record.json"))) == 1


@pytest.mark.parametrize("name", ["-", "/dev/stdout"])
def test_a_result_on_stdout_by_any_name_is_stdout_alone_and_its_summary_goes_to_stderr(tmp_path, name):
    sim = subprocess.run([*_exe(), "simulate", "-o", name, "--unit-seed", "3"], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert sim.returncode == 0 and sim.stdout.startswith("t,pose,segment"), sim.stderr
    assert sim.stdout.rstrip().splitlines()[-1].count(",") == 11 and "17250 samples" in sim.stderr
    assert "--field-intensity" in sim.stderr and not os.path.exists(f"{name}.json")    # no sidecar beside a stream
    (tmp_path / "a.csv").write_text(sim.stdout)
    fit = subprocess.run([*_exe(), "fit", str(tmp_path / "a.csv"), "--method", "multiposition", "--field-intensity",
                          "50.94", "--field-inclination", "65.99", "-o", name], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert fit.returncode == 0 and json.loads(fit.stdout)["method"] == "multiposition", fit.stdout[-300:]
    assert f"12 parameters -> {name}" in fit.stderr


@pytest.mark.sim
@pytest.mark.slow
def test_a_command_started_with_stdout_closed_runs_as_with_its_output_thrown_away(tmp_path):
    """`run >&-` ended in an AttributeError's traceback and exit 1 (FAIL) with the unit stored PASS; the
    first file a command opened could take descriptor 1."""
    def closed_stdout():
        os.close(1)
    for argv in (["init", str(tmp_path / "i")],
                 ["run", "--station", "sim", "--recipe", "quick", "--data-dir", str(tmp_path / "d"),
                  "--time-scale", "40"]):
        p = subprocess.run([*_exe(), *argv], preexec_fn=closed_stdout, stderr=subprocess.PIPE, text=True,
                           cwd=ROOT, timeout=300)
        assert p.returncode == 0 and "Traceback" not in p.stderr and "internal error" not in p.stderr, p.stderr
    assert len([f for f in (tmp_path / "i").rglob("*") if f.is_file()]) == 8
    assert len(list((tmp_path / "d").glob("SIM*/*/record.json"))) == 1


@pytest.mark.sim
@pytest.mark.slow
def test_a_loop_whose_stdout_reader_goes_stops_says_why_on_stderr_and_starts_no_other_unit(tmp_path):
    """`run --loop | head -1`: exit 4 with nothing said; the prompts on stdout were what head read."""
    p = subprocess.Popen([*_exe(), "run", "--station", "sim", "--recipe", "quick", "--loop", "--data-dir",
                          str(tmp_path / "d"), "--time-scale", "40"], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    p.stdin.write(b"\n\n\n")                         # three units asked for, each serial read from the unit
    p.stdin.close()
    first = p.stdout.readline().decode()
    p.stdout.close()
    err = p.stderr.read().decode()
    p.wait(timeout=300)
    assert first.startswith("SIM000001: PASS"), (first, err)      # a verdict, never a prompt
    assert p.returncode == 4 and "Traceback" not in err, (p.returncode, err)
    assert "stopped: stdout's reader has gone; the units' records are stored; no other unit is started" in err
    # the first unit's lines may all be in the pipe before it closes: the second's verdict line meets it then
    assert len(list((tmp_path / "d").glob("SIM*/*/record.json"))) in (1, 2)


def test_a_fit_reads_stdin_and_writes_stdout(tmp_path):
    sim = cli("simulate", "-o", "-", "--unit-seed", 3)
    assert sim.returncode == 0 and sim.stdout.startswith("t,pose,segment") and "--field-intensity" in sim.stderr
    p = subprocess.run([*_exe(), "fit", "-", "--method", "multiposition", "--field-intensity", "50.94",
                        "--field-inclination", "65.99", "--no-validate", "-o", "-"], input=sim.stdout,
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    assert '"method": "multiposition"' in p.stdout and "12 parameters -> -" in p.stderr


def test_a_symlinked_output_stays_a_link_and_its_target_is_replaced(tmp_path):
    target, link = tmp_path / "params.json", tmp_path / "current.json"
    target.write_text("old\n")
    link.symlink_to(target.name)
    atomic_write_text(link, "new\n")
    assert link.is_symlink() and target.read_text() == "new\n"


def test_a_device_or_fifo_output_is_written_not_replaced(tmp_path):
    """A terminal (a character device, as /dev/null is) and a FIFO are written, never replaced. The device
    is a pty of the test's own, not /dev/null: code that wrongly replaced it would fail here (nothing may
    be created in /dev/pts) instead of replacing the machine's /dev/null, as root may."""
    master, slave = os.openpty()
    try:
        device = os.ttyname(slave)
        before = os.stat(device)
        atomic_write_text(device, "to the terminal\n")
        after = os.stat(device)
        assert stat.S_ISCHR(after.st_mode) and after.st_ino == before.st_ino
        assert os.read(master, 100).replace(b"\r", b"") == b"to the terminal\n"
    finally:
        os.close(master)
        os.close(slave)
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    atomic_write_text(fifo, "through the pipe\n")
    reader.join(10)
    assert got == ["through the pipe\n"] and stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_an_input_that_is_a_device_or_too_large_is_refused_at_once(tmp_path):
    with pytest.raises(InputError, match="is a device"):
        read_text("/dev/zero", 1 << 20, "recipe")
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * 2048)
    with pytest.raises(InputError, match="more than the recipe may hold"):
        read_text(big, 1024, "recipe")
    fifo = tmp_path / "in"
    os.mkfifo(fifo)
    threading.Thread(target=lambda: fifo.write_bytes(b"x" * 5000)).start()
    with pytest.raises(InputError, match="more than the recipe may hold"):
        with input_file(fifo, 1024, "recipe"):
            pass


@pytest.mark.parametrize("args", [["fit", "/dev/zero", "--method", "dynamic", "-o", "x.json"],
                                  ["evaluate", "{cal}", "--params", "/dev/zero"]])
def test_dev_zero_as_an_input_is_one_line_and_exit_2(tmp_path, args):
    cal = tmp_path / "cal.csv"
    assert cli("simulate", "-o", cal).returncode == 0
    p = cli(*[a.format(cal=cal) for a in args], cwd=tmp_path)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "/dev/zero: is a device" in p.stderr, p.stderr


@pytest.mark.parametrize("args, needle", [
    (["fit", "{one}", "--method", "dynamic", "-o", "x.json"], "1 data rows; a dataset needs at least 3"),
    (["evaluate", "{one}", "--params", "{cal}"], "1 data rows"),
    (["fit", "{ragged}", "--method", "dynamic", "-o", "x.json"], "line 3: 13 fields, header has 12"),
    (["simulate", "-o", "s.csv", "--sample-rate", "0"], "--sample-rate: '0': expected a finite number from 1"),
    (["simulate", "-o", "s.csv", "--static-points", "0"], "--static-points: '0': expected an integer from 1"),
    (["simulate", "-o", "s.csv", "--dwell", "1e308"], "--dwell: '1e308': expected a finite number"),
    (["results", "--store", "/dev/zero", "show", "X"], "/dev/zero: is a device"),
    (["run", "--station", "/dev/zero", "--recipe", "{quick}"], "/dev/zero: is a device"),
    (["run", "--station", "{sim}", "--recipe", "/dev/zero"], "/dev/zero: is a device"),
    (["run", "--station", "{sim}", "--recipe", "{quick}", "--time-scale", "1e308"], "--time-scale 1e+308 is outside"),
    (["run", "--station", "{sim}", "--recipe", "{quick}", "--endpoints", "{ep}"], "time_scale: missing or malformed"),
])
def test_the_fault_matrix_bad_inputs_are_one_line_and_exit_2(tmp_path, args, needle):
    cal = tmp_path / "cal.csv"
    assert cli("simulate", "-o", cal).returncode == 0
    lines = cal.read_text().splitlines()
    (tmp_path / "one.csv").write_text("\n".join(lines[:2]) + "\n")
    (tmp_path / "ragged.csv").write_text("\n".join(lines[:2] + [lines[2] + ",7"] + lines[3:20]) + "\n")
    (tmp_path / "ep.json").write_text('{"format": "compass-eol/sim-endpoints/1"}\n')
    names = {
        "one": tmp_path / "one.csv",
        "cal": cal,
        "ragged": tmp_path / "ragged.csv",
        "ep": tmp_path / "ep.json",
        "quick": ROOT / "compass_eol" / "recipes" / "quick.toml",
        "sim": ROOT / "compass_eol" / "stations" / "sim.toml",
    }
    p = cli(*[a.format(**names) for a in args], cwd=tmp_path)
    assert p.returncode == 2, p.stdout + p.stderr
    assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr
