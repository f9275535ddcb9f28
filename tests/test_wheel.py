"""The wheel is what ships: build it from a copy of this checkout, install it with ``[all]`` into a fresh
venv outside the checkout, and run it from an empty folder as a new user would: ``init``, ``demo``,
``doctor``, ``results report`` and the panel (its page, its catalogues, a unit through the API).

An editable install serves the package from the checkout and hides a file the wheel leaves out (the
panel's catalogues once were); this lane sees only what a factory PC gets. ``make test-wheel`` runs it
alone. It needs pip to reach an index (or its cache) for the build backend and the dependencies."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import urllib.request
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "compass_eol"
#: What the copy of the checkout leaves out: built and cached files, never part of a wheel's source.
NOT_SOURCE = shutil.ignore_patterns(".venv", ".git", "build", "dist", "*.egg-info", "__pycache__", "*.pyc",
                                    ".pytest_cache", "data", "out")
# one pytest-xdist worker for the module (make's --dist loadgroup): its tests share one built wheel and venv
pytestmark = [pytest.mark.wheel, pytest.mark.xdist_group("wheel")]


def _run(cmd: list, cwd: Path, env: dict, timeout_s: float = 900.0, ok: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout_s)
    if ok:
        assert done.returncode == 0, f"{' '.join(map(str, cmd))}: exit {done.returncode}\n{done.stdout}\n{done.stderr}"
    return done


def _data_files() -> set[str]:
    """Every file of the package that is not Python source: each must be in the wheel."""
    return {p.relative_to(ROOT).as_posix() for p in PACKAGE.rglob("*")
            if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".py", ".pyc")}


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    """The wheel, built from a copy of the checkout, installed with [all] into a fresh venv."""
    top = tmp_path_factory.mktemp("wheel-lane")
    source, dist, venv = top / "source", top / "dist", top / "venv"
    shutil.copytree(ROOT, source, ignore=NOT_SOURCE)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", dist, source], top, env)
    wheel = next(dist.glob("compass_eol-*.whl"))
    base = getattr(sys, "_base_executable", sys.executable)
    _run([base, "-m", "venv", venv], top, env)
    _run([venv / "bin" / "python", "-m", "pip", "install", "--quiet", f"{wheel}[all]"], top, env)
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    empty = top / "line"
    empty.mkdir()
    return {"wheel": wheel, "venv": venv, "env": env, "cwd": empty, "python": venv / "bin" / "python"}


def test_the_wheel_holds_every_data_file_of_the_package(installed):
    with zipfile.ZipFile(installed["wheel"]) as whl:
        names = set(whl.namelist())
    missing = sorted(_data_files() - names)
    assert not missing, f"the wheel leaves out {len(missing)} package file(s): {missing[:10]}"


def test_the_installed_package_is_the_wheel_not_the_checkout(installed):
    where = _run([installed["python"], "-c", "import compass_eol; print(compass_eol.__file__)"],
                 installed["cwd"], installed["env"]).stdout.strip()
    assert str(installed["venv"]) in where and str(ROOT) not in where


def test_demo_doctor_and_report_run_from_an_empty_folder(installed):
    cwd, env = installed["cwd"], installed["env"]
    _run(["compass-eol", "init", "bench"], cwd, env)
    demo = _run(["compass-eol", "demo", "--recipe", "quick", "--data-dir", "demo-data"], cwd, env)
    assert "PASS" in demo.stdout, demo.stdout
    doctor = _run(["compass-eol", "doctor", "--station", "sim", "--json"], cwd, env, ok=False)
    assert doctor.returncode == 0, doctor.stdout + doctor.stderr
    assert json.loads(doctor.stdout), doctor.stdout
    store = ["compass-eol", "results", "--store", "demo-data/results.sqlite"]
    listed = _run(store + ["list", "--json"], cwd, env)
    serial = json.loads(listed.stdout.splitlines()[0])["serial"]      # one JSON object per line
    _run(store + ["report", serial, "-o", "report.html"], cwd, env)
    page = (cwd / "report.html").read_text()
    assert serial in page and "PASS" in page


def _panel(installed, tmp: Path) -> tuple[subprocess.Popen, str]:
    station = tmp / "station.toml"
    # a line controller's start: the station names it (docs/panel.md)
    shipped = (PACKAGE / "stations" / "sim.toml").read_text()
    station.write_text(shipped.replace("[panel]\n", "[panel]\nremote_start = true\n", 1))
    url_file = tmp / "url"
    proc = subprocess.Popen(["compass-eol", "panel", "--station", station, "--recipe", "quick", "--bind",
                             "127.0.0.1:0", "--url-file", url_file, "--data-dir", tmp / "panel-data"],
                            cwd=installed["cwd"], env=installed["env"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (url_file.exists() and url_file.read_text().strip()):
        assert proc.poll() is None, f"the panel exited {proc.returncode}: {proc.stderr.read()}"
        assert time.monotonic() < deadline, "the panel wrote no URL in 120 s"
        time.sleep(0.1)
    return proc, url_file.read_text().strip().rstrip("/")


def _get(url: str) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=20) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, b""


def test_the_installed_panel_serves_its_page_and_catalogues_and_runs_a_unit(installed, tmp_path):
    proc, url = _panel(installed, tmp_path)
    try:
        status, page = _get(url + "/")
        assert status == 200
        for lang in ("en", "de", "zh-CN"):
            status, body = _get(f"{url}/static/i18n/{lang}.json")
            assert status == 200, f"/static/i18n/{lang}.json answered {status}"
            assert json.loads(body)
        for name in ("panel.js", "screens.js", "input.js", "plot.js", "panel.css"):
            assert _get(f"{url}/static/{name}")[0] == 200, name
        _page_speaks_its_catalogue(url)
        _unit_through_the_api(installed, url)
    finally:
        proc.terminate()
        proc.wait(60)
    assert proc.returncode == 0, proc.stderr.read()


#: Run inside the installed venv: the package's own API client claims control, starts one unit and
#: waits for its verdict (a line controller's start: the station names remote_start).
API_UNIT = """
import json, sys
from compass_eol.panel.harness import ApiClient
client = ApiClient(sys.argv[1])
assert client.claim("lane", "wheel-lane") == 200
client.wait(lambda s: s["state"] == "ready", "ready", 60)
serial = client.state()["unit_on_fixture"]["1"]
status, doc = client.call("/api/arm", {"units": {"1": serial}})
assert status == 200, (status, doc)
status, doc = client.call("/api/start", {})
assert status == 200, (status, doc)
s = client.wait(lambda s: s["state"] == "done", "done", 300)
print(json.dumps([u.get("verdict") for u in s["units"]]))
"""


def _page_speaks_its_catalogue(url: str) -> None:
    """The page in Chromium: the header drawn from the catalogue (a missing catalogue leaves raw keys such
    as ``link.up`` and no header)."""
    from compass_eol.panel.browser import BrowserMissing, chromium
    from compass_eol.panel.pagedriver import wait

    from .pg import require_service
    try:
        d = chromium(1280, 720)
    except BrowserMissing as e:
        require_service(str(e))
    try:
        d.get(url + "/")
        wait(d, lambda d: d.execute_script("return document.getElementById('link').textContent") == "connected",
             "the header's link state from the catalogue")
        text = d.execute_script("return document.body.innerText")
        assert "link.up" not in text and "seat.claim" not in text, text[:400]
    finally:
        d.quit()


def _unit_through_the_api(installed, url: str) -> None:
    done = _run([installed["python"], "-c", API_UNIT, url], installed["cwd"], installed["env"])
    assert json.loads(done.stdout.strip().splitlines()[-1]) == ["PASS"], done.stdout


ACME = ROOT / "examples" / "acme-compass"


@pytest.fixture(scope="module")
def acme(installed, tmp_path_factory) -> dict:
    """examples/acme-compass built into its own wheel and installed beside the compass-eol wheel, as a factory
    installs its plugin; a station config naming it, and its own tests' folder."""
    top = tmp_path_factory.mktemp("acme")
    shutil.copytree(ACME, top / "source", ignore=NOT_SOURCE)
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", top / "dist", top / "source"], top,
         installed["env"])
    wheel = next((top / "dist").glob("acme_compass-*.whl"))
    _run([installed["python"], "-m", "pip", "install", "--quiet", f"{wheel}[test]"], top, installed["env"])
    station = top / "acme.toml"
    text = (PACKAGE / "stations" / "sim.toml").read_text()
    station.write_text(text.replace("[compass]\n", '[compass]\nprotocol = "acme-s1"\n', 1))
    return {**installed, "station": station, "tests": top / "source" / "tests"}


def test_a_factory_plugin_from_its_own_wheel_runs_a_station_on_its_twin(acme, tmp_path):
    """The example plugin (its own ASCII protocol, a unit that holds only the static model, its own twin): its own
    tests pass; it conforms, and not with a fault its twin honours; a good unit PASSes and a slow one FAILs, each
    record naming the plugin, the static model it held and the block version the unit committed, read back."""
    env, cwd = acme["env"], acme["cwd"]
    own = _run([acme["python"], "-m", "pytest", "-q", "-p", "no:cacheprovider", acme["tests"]], cwd, env, ok=False)
    assert own.returncode == 0, own.stdout + own.stderr
    listed = _run(["compass-eol", "plugins"], cwd, env).stdout
    assert "acme-s1          acme-compass 0.1.0" in listed and "holds the static model only" in listed, listed
    kit = _run(["compass-eol", "conformance", "--compass", "acme-s1", "--sim", "--time-scale", "3"], cwd, env)
    assert "FAIL" not in kit.stdout and "conforms (16 checks passed, 2 not asked)" in kit.stderr, kit.stdout
    broken = _run(["compass-eol", "conformance", "--compass", "acme-s1", "--sim", "--time-scale", "3", "--fault",
                   "bad_crc:compass"], cwd, env, ok=False)
    assert broken.returncode == 1 and "FAIL parameter block" not in broken.stdout, broken.stdout
    assert "FAIL write, read back, commit: " in broken.stdout, broken.stdout
    mismatch = _run(["compass-eol", "conformance", "--compass", "acme-s1", "--sim", "--time-scale", "3", "--fault",
                     "readback_mismatch:compass"], cwd, env, ok=False)
    assert mismatch.returncode == 1 and "block read back differs from the one written" in mismatch.stdout
    for kind, want in (("good", 0), ("slow_sensor", 1)):
        data = tmp_path / kind
        run = _run(["compass-eol", "run", "--station", acme["station"], "--recipe", "quick", "--time-scale", "40",
                    "--unit-kind", kind, "--data-dir", data], cwd, env, ok=False)
        assert run.returncode == want, run.stdout + run.stderr
        (record,) = data.glob("*/*/record.json")
        doc = json.loads(record.read_text())
        compass = doc["fixture"]["compass"]
        assert compass["plugin"] == {"name": "acme-s1", "package": "acme-compass", "version": "0.1.0"}
        assert compass["holds"]["model"] == "static" and compass["holds"]["identity"] == "version"
        params = doc["params"]
        assert params["method"] == "multiposition" and params["committed"] is True, params
        assert params["held"] == {"source": "committed", "crc32": params["written_crc32"]} == {
            "source": "committed", "crc32": "0x00000002"}, params
