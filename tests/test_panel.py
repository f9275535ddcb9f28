"""The operator panel without a browser: access rules, the event fan-out, the live error, recipe prompts,
and the real command as a process (a non-loopback bind and its token; SIGTERM in the middle of a run)."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from compass_eol.fixture.compass.driver import SampleBlock
from compass_eol.fixture.reference import ReferenceSample
from compass_eol.panel.access import Access, AccessError, parse_bind
from compass_eol.panel.events import RESYNC, Hub, QUEUE_EVENTS
from compass_eol.recipes.recipe import RecipeError, load_recipe
from compass_eol.streams.live import LiveError
from compass_eol.streams.recorder import Label

from compass_eol.panel.harness import ApiClient, PanelThread

from .helpers import SteppedClock, own_ipv4, wait_until

pytestmark = pytest.mark.sim

ROOT = Path(__file__).resolve().parents[1]
STATION = ROOT / "compass_eol" / "stations" / "sim.toml"
QUICK = ROOT / "compass_eol" / "recipes" / "quick.toml"
CLI = [sys.executable, "-m", "compass_eol"]


# -- access ------------------------------------------------------------------------------

def test_a_loopback_bind_needs_no_token_but_answers_loopback_host_names_only():
    a = Access.for_bind("127.0.0.1", 8080, None, "c" * 32)
    assert a.token is None and not a.public
    assert a.host_ok("127.0.0.1:8080") and a.host_ok("localhost:8080") and a.host_ok("[::1]:8080")
    assert not a.host_ok("evil.example:8080") and not a.host_ok("")      # DNS rebinding


def test_any_other_bind_gets_a_token_and_checks_it_everywhere():
    a = Access.for_bind("0.0.0.0", 8080, None, "c" * 32, station="LINE3/ST1")
    assert a.public and a.token and len(a.token) >= 24
    assert a.token_ok({}, "", 8080) == (False, False)
    assert a.token_ok({"authorization": f"Bearer {a.token}"}, "", 8080) == (True, False)
    assert a.cookie_name(8080) == "compass_eol_panel_LINE3_ST1_8080"
    assert a.token_ok({"cookie": f"compass_eol_panel_LINE3_ST1_8080={a.token}"}, "", 8080) == (True, False)
    # another panel's cookie on this host (another port, the same station id): not this panel's
    assert a.token_ok({"cookie": f"compass_eol_panel_LINE3_ST1_8081={a.token}"}, "", 8080) == (False, False)
    assert a.cookie_header(8080).startswith(f"compass_eol_panel_LINE3_ST1_8080={a.token}; Path=/; HttpOnly")
    assert a.token_ok({}, f"token={a.token}", 8080) == (True, True)    # set the cookie, reload without it
    assert a.token_ok({"authorization": "Bearer nope"}, "token=nope", 8080) == (False, False)


def test_a_state_change_needs_the_pages_csrf_value_a_json_body_and_its_own_origin():
    a = Access.for_bind("127.0.0.1", 8080, None, "s" * 32)
    ok = {"x-csrf-token": "s" * 32, "content-type": "application/json", "host": "127.0.0.1:8080"}
    assert a.csrf_ok(ok, "http") == ""
    assert "CSRF" in a.csrf_ok({**ok, "x-csrf-token": "t" * 32}, "http")
    assert "JSON" in a.csrf_ok({**ok, "content-type": "text/plain"}, "http")    # a plain form post
    assert "cross-origin" in a.csrf_ok({**ok, "origin": "http://evil.example"}, "http")
    assert a.csrf_ok({**ok, "origin": "http://127.0.0.1:8080"}, "http") == ""


@pytest.mark.parametrize("bad", ["8080", ":8080", "host:port", "127.0.0.1:70000"])
def test_a_malformed_bind_is_refused_naming_the_flag(bad):
    with pytest.raises(AccessError, match="--bind"):
        parse_bind(bad)


# -- the event fan-out ---------------------------------------------------------------------

@pytest.mark.slow
def test_a_viewer_that_falls_behind_is_resynchronised_not_waited_for():
    async def go():
        hub = Hub()
        slow, fast = hub.subscribe(), hub.subscribe()
        for i in range(QUEUE_EVENTS + 5):
            hub.publish("live", {"i": i})
            await fast.get(1.0)
        items = [await slow.get(0.1) for _ in range(QUEUE_EVENTS + 5)]
        got = [x for x in items if x is not None]
        assert got[0][0] == RESYNC and slow.resyncs == 1       # told to take a fresh snapshot, then what came after
        assert [json.loads(d)["i"] for _, d in got[1:]] == list(range(QUEUE_EVENTS + 1, QUEUE_EVENTS + 5))
        hub.publish("state", {"x": float("nan")})              # not JSON: sent as null, never an error
        assert json.loads((await fast.get(1.0))[1]) == {"x": None}
    asyncio.run(go())


# -- the live heading error ----------------------------------------------------------------

class _Recorder:
    """What LiveError reads of a StreamRecorder: blocks, reference samples and labels so far."""

    def __init__(self):
        self.blocks, self.ref, self.labels = [], [], []

    def since(self, nb, nr):
        return self.blocks[nb:], self.ref[nr:], list(self.labels)


def _block(counters, headings):
    n = len(counters)
    z = np.zeros((n, 3))
    return SampleBlock(np.array(counters, np.int64), z, z, np.array(headings, float), np.zeros(n), np.zeros(n))


def _ref(count, heading):
    return ReferenceSample(0.0, heading, 0.0, 0.0, count)


def test_the_live_error_pairs_each_reference_sample_with_the_compass_sample_that_triggered_it():
    rec = _Recorder()
    rec.labels = [Label(0, "calibration", 0, "static"), Label(10, "calibration", 0, "dynamic")]
    rec.blocks.append(_block(range(20), [float(10 * k) for k in range(20)]))
    # SyncIn count c belongs to compass sample c - 1; the reference lags the compass by one sample here
    rec.ref.extend(_ref(k + 1, 10.0 * k - 0.5) for k in range(20))
    live = LiveError(rec, 100.0)
    pts = live.take(max_points=100)
    assert len(pts) == 20 and all(abs(p[1] - 0.5) < 1e-9 for p in pts)
    assert [p[2] for p in pts] == ["static"] * 10 + ["dynamic"] * 10
    assert pts[5][0] == pytest.approx(0.05)                         # fixture time from the first sample
    assert live.summary()["static"]["rms_deg"] == pytest.approx(0.5)
    rec.ref.append(_ref(5000, 0.0))                                 # a count no compass sample has
    assert live.take() == []
    rec.blocks.append(_block([20], [359.0]))
    rec.ref.append(_ref(21, 1.0))                                   # wraps: -2 deg, not 358
    assert live.take()[0][1] == pytest.approx(-2.0)


def test_the_live_view_is_thinned_to_a_few_points_per_update_but_its_rms_counts_every_sample():
    rec = _Recorder()
    rec.labels = [Label(0, "verification", 0, "dynamic")]
    n = 1000
    rec.blocks.append(_block(range(n), np.zeros(n)))
    err = np.where(np.arange(n) % 2, 1.0, -1.0)
    rec.ref.extend(_ref(k + 1, -err[k]) for k in range(n))
    live = LiveError(rec, 100.0)
    assert len(live.take(max_points=40)) == 40
    assert live.summary()["dynamic"] == {"n": n, "rms_deg": pytest.approx(1.0)}


def test_another_slots_live_error_pairs_through_the_sync_units_counter_and_the_slots_mounting():
    from compass_eol.streams.live import PairedLiveError
    clock, own = _Recorder(), _Recorder()
    clock.labels = [Label(100, "verification", 0, "static"), Label(110, "verification", 0, "dynamic")]
    clock.blocks.append(_block(range(100, 120), np.zeros(20)))
    own.blocks.append(_block(range(7000, 7020), [(90.0 + 10 * k + 0.25) % 360 for k in range(20)]))
    clock.ref.extend(_ref(c + 1, 10.0 * (c - 100)) for c in range(100, 120))     # the table's heading
    live = PairedLiveError(own, 100.0, clock=clock, mount_deg=(90.0, 0.0, 0.0))  # turned 90 deg on the table
    pts = live.take(max_points=100)
    assert len(pts) == 20 and all(p[1] == pytest.approx(0.25) for p in pts)
    assert [p[2] for p in pts] == ["static"] * 10 + ["dynamic"] * 10
    assert live.summary()["dynamic"]["rms_deg"] == pytest.approx(0.25)


# -- recipe prompts ------------------------------------------------------------------------

def _recipe_with(tmp_path, extra: str) -> Path:
    p = tmp_path / "r.toml"
    p.write_text(QUICK.read_text() + extra)
    return p


def test_the_shipped_recipe_shows_its_steps_with_a_picture_beside_it():
    r = load_recipe(ROOT / "compass_eol" / "recipes" / "five_pose.toml")
    assert len(r.prompts) == 2 and Path(r.prompts[0].picture).is_file() and len(r.prompts[0].picture_sha256) == 64


@pytest.mark.parametrize("extra, key", [
    ('[[prompts]]\ntext = ""\n', "prompts[0].text"),
    ('[[prompts]]\ntext = "place it"\npicture = "../../etc/passwd.png"\n', "prompts[0].picture"),
    ('[[prompts]]\ntext = "place it"\npicture = "missing.png"\n', "prompts[0].picture"),
    ('[[prompts]]\ntext = "place it"\npicture = "r.toml"\n', "prompts[0].picture"),
    ('[[prompts]]\ntext = "place it"\nconfirm = "ok"\n', "prompts[0].confirm"),
])
def test_a_bad_prompt_is_refused_naming_the_key(tmp_path, extra, key):
    with pytest.raises(RecipeError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load_recipe(_recipe_with(tmp_path, extra))


# -- the real command ----------------------------------------------------------------------

def _start_panel(tmp_path, *args, env=None, station=STATION) -> tuple[subprocess.Popen, str]:
    url_file = tmp_path / "url.txt"
    proc = subprocess.Popen([*CLI, "panel", "--station", str(station), "--recipe", str(QUICK), "--url-file",
                             str(url_file), "--data-dir", str(tmp_path / "data"), *map(str, args)],
                            cwd=ROOT, env={**os.environ, **(env or {})}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not url_file.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"the panel did not start: {proc.communicate()[1]}")
        time.sleep(0.05)
    return proc, url_file.read_text().strip()


def _status(url: str, headers=None, data: bytes | None = None) -> int:
    req = urllib.request.Request(url, data=data, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *a, **k):
        return None


def test_a_non_loopback_bind_needs_the_token_which_is_never_printed_and_whose_files_only_the_user_reads(
        tmp_path):
    proc, url = _start_panel(tmp_path, "--bind", "0.0.0.0:0")
    try:
        token_file = tmp_path / "data" / "panel" / "token-SIM-01"
        token = token_file.read_text().strip()
        assert url.endswith(f"/?token={token}")             # the URL file holds the whole URL, for a kiosk
        base = "http://127.0.0.1:" + url.split(":")[2].split("/")[0]
        for path in ("/", "/api/state", "/api/events", "/static/panel.js", "/api/session"):
            assert _status(base + path) == 401, path
        assert _status(base + "/api/state", {"Authorization": "Bearer " + "x" * len(token)}) == 401
        assert _status(base + "/api/state", {"Authorization": f"Bearer {token}"}) == 200
        # the URL sets the cookie and reloads without the token in it
        opener = urllib.request.build_opener(_NoRedirect)
        with pytest.raises(urllib.error.HTTPError) as e:
            opener.open(f"{base}/?token={token}", timeout=10)
        assert e.value.code == 303 and e.value.headers["Location"] == "/"
        cookie = e.value.headers["Set-Cookie"].split(";")[0]
        assert "HttpOnly" in e.value.headers["Set-Cookie"] and "SameSite=Strict" in e.value.headers["Set-Cookie"]
        assert _status(base + "/api/state", {"Cookie": cookie}) == 200
        # with the token but without the page's CSRF value, nothing starts
        assert _status(base + "/api/arm", {"Cookie": cookie, "Content-Type": "application/json"},
                       b'{"serial": "SIM000001"}') == 403
        # a Host this machine is not known by: a request meant for another server, or DNS rebinding
        assert _status(base + "/api/state", {"Authorization": f"Bearer {token}", "Host": "evil.example"}) == 421
        # bound to every address: each of the machine's own addresses is a name a tablet may open it by
        for addr in own_ipv4():
            assert _status(base + "/api/state", {"Authorization": f"Bearer {token}", "Host": addr}) == 200, addr
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert token not in out + err and str(token_file) in err and "Traceback" not in err
    for f in (token_file, tmp_path / "url.txt"):
        assert not f.exists() or f.stat().st_mode & 0o777 == 0o600, f


def test_a_token_from_the_environment_is_used_and_never_printed(tmp_path):
    secret = "panel-token-" + "z" * 20
    proc, url = _start_panel(tmp_path, "--bind", "0.0.0.0:0", env={"COMPASS_EOL_PANEL_TOKEN": secret})
    try:
        assert (tmp_path / "url.txt").stat().st_mode & 0o777 == 0o600
        base = url.split("?")[0].replace(url.split("/")[2].split(":")[0], "127.0.0.1")
        assert _status(base + "api/state") == 401
        assert _status(base + "api/state", {"Authorization": f"Bearer {secret}"}) == 200
        assert _status(base + "api/state", {"Authorization": f"Bearer {secret}", "Host": "panel.example"}) == 421
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    assert secret not in out + err and "COMPASS_EOL_PANEL_TOKEN" in err


def test_a_host_the_station_config_names_is_answered_on_a_public_bind():
    a = Access.for_bind("0.0.0.0", 8080, "t" * 24, "c" * 32, hostnames=("panel.line3.example",))
    assert a.host_ok("panel.line3.example:8080") and a.host_ok("PANEL.line3.example")
    assert a.host_ok("127.0.0.1:8080") and a.host_ok("localhost")                # the station PC's own
    assert not a.host_ok("evil.example:8080") and not a.host_ok("")








@pytest.mark.sim
@pytest.mark.slow
def test_sigterm_in_the_middle_of_a_run_aborts_it_levels_the_stage_and_stores_it(tmp_path, sim_factory):
    sim = sim_factory(time_scale=20.0)
    ep = tmp_path / "ep.json"
    sim.write_endpoints(ep)
    url_file = tmp_path / "url.txt"
    proc = subprocess.Popen([*CLI, "panel", "--station", str(STATION), "--recipe", str(QUICK), "--endpoints", str(ep),
                             "--bind", "127.0.0.1:0", "--url-file", str(url_file), "--data-dir",
                             str(tmp_path / "data")], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        wait_until(url_file.exists, "the panel's URL")
        op = ApiClient(url_file.read_text().strip())
        assert op.claim("OP1") == 200
        assert op.start_unit("SIM000001")[0] == 200
        wait_until(lambda: sim.drives["pitch"].kin.state(sim.clock.now())[0] < -10.0, "the stage tilted")
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    now = sim.clock.now()
    assert not any(d.kin.moving(now) for d in sim.drives.values())
    assert all(abs(sim.drives[a].kin.state(now)[0]) < 0.1 for a in ("pitch", "roll"))
    rec = json.loads(next((tmp_path / "data" / "SIM000001").glob("*/record.json")).read_text())
    assert rec["verdict"] == "ABORTED" and rec["reason"] == "SIGTERM received" and rec["phase"] == "calibration"


# -- the panel's rules over HTTP (no browser, no run) -----------------------------------------

def test_the_station_can_require_an_operator_and_a_serial_pattern_and_steps_are_confirmed_in_order(tmp_path):
    station = tmp_path / "station.toml"
    text = STATION.read_text().replace('id = "SIM-01"', 'id = "SIM-01"\nserial_pattern = "SIM[0-9]{6}"')
    station.write_text(text.replace("serial_from_unit = true", "serial_from_unit = true\nrequire_operator = true"))
    recipe = tmp_path / "r.toml"
    recipe.write_text(QUICK.read_text() + '\n[[prompts]]\ntext = "place it"\n\n[[prompts]]\ntext = "close the lid"\n')
    with PanelThread(station, recipe, tmp_path / "data") as p:
        p.control.clock = clock = SteppedClock()
        op = ApiClient(p.url)
        op.claim("")
        assert op.call("/api/arm", {"serial": "SIM000001"}) == (
            400, {"error": "enter your operator id first (this station requires one)"})
        code, body = op.call("/api/arm", {"serial": "XYZ-1", "operator": "op 1"})
        assert code == 400 and "serial pattern SIM[0-9]{6}" in body["error"]
        assert op.call("/api/arm", {"serial": "SIM000001", "operator": "op<1>"})[0] == 400
        assert op.call("/api/arm", {"serial": "SIM000001", "operator": "op 1"})[0] == 200
        assert op.state()["state"] == "prompts" and op.state()["header"]["operator"] == "op 1"
        assert op.call("/api/arm", {"serial": "SIM000001"})[0] == 409      # one unit at a time
        clock.t += 5.0
        assert op.call("/api/confirm", {"step": 1, "held_s": 2.0})[0] == 409     # not the step on screen
        assert op.call("/api/confirm", {"step": 0, "held_s": 2.0})[0] == 200
        assert op.state()["step"] == 1
        assert op.call("/api/cancel", {})[0] == 200
        s = op.state()
        assert s["state"] == "ready" and "nothing was run" in s["message"]
        assert p.sim.snapshot()["axes"]["azimuth"]["writes"] == 0 and not (tmp_path / "data" / "SIM000001").exists()


def test_reports_are_served_only_from_checked_run_folders_with_a_policy_that_runs_no_script(tmp_path):
    with PanelThread(STATION, QUICK, tmp_path / "data") as p:
        run = tmp_path / "data" / "SIM000001" / "20261215T010203Z-0123abcd"
        run.mkdir(parents=True)
        (run / "report.html").write_text("<html><title>r</title></html>")
        (tmp_path / "secret.html").write_text("no")
        with urllib.request.urlopen(p.url + "runs/SIM000001/20261215T010203Z-0123abcd/report.html") as r:
            assert r.read() == b"<html><title>r</title></html>"
            assert "script-src" not in r.headers["Content-Security-Policy"]
            assert r.headers["Content-Security-Policy"].startswith("default-src 'none'")
        for bad in ("runs/..%2F..%2F/20261215T010203Z-0123abcd/report.html", "runs/SIM000001/..%2F..%2Fsecret.html/"
                    "report.html", "runs/SIM000001/notafolder/report.html", "runs/.hidden/x/report.html",
                    "recipe/picture/0", "recipe/picture/-1"):
            assert _status(p.url + bad) == 404, bad
        with urllib.request.urlopen(p.url) as r:
            csp = r.headers["Content-Security-Policy"]
            assert "script-src" not in csp and "default-src 'self'" in csp and r.headers["X-Frame-Options"] == "DENY"


@pytest.mark.sim
def test_run_refuses_a_serial_outside_the_stations_pattern_before_anything_starts(tmp_path):
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text().replace('id = "SIM-01"', 'id = "SIM-01"\nserial_pattern = "SIM[0-9]{6}"'))
    p = subprocess.run([*CLI, "run", "--station", str(station), "--recipe", str(QUICK), "--serial", "ABC",
                        "--data-dir", str(tmp_path / "data")], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "does not match this station's serial pattern" in p.stderr
    assert not (tmp_path / "data").exists()


@pytest.mark.slow
def test_the_panel_refuses_a_start_its_gates_refuse_and_marks_engineering_mode(tmp_path):
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text() + '\n[golden]\nevery_hours = 8\n\n[[golden.units]]\nserial = "GOLD01"\n'
                       '[golden.units.baseline.hard_iron_x_uT]\nexpected = 1.0\ntolerance = 2.0\n')
    with PanelThread(station, QUICK, tmp_path / "data") as p:
        op = ApiClient(p.url)
        op.claim("OP1")
        code, body = op.call("/api/arm", {"serial": "SIM000001"})
        assert code == 409 and "golden check required on SIM-01: no GOLDEN-PASS yet" in body["error"]
        code, body = op.call("/api/arm", {"serial": "GOLD01"})         # the master, never a product
        assert code == 409 and "serial GOLD01 is a golden unit of SIM-01" in body["error"]
        assert op.state()["state"] == "ready" and p.sim.snapshot()["axes"]["azimuth"]["writes"] == 0
    with PanelThread(station, QUICK, tmp_path / "data2", engineering=True) as p:
        op = ApiClient(p.url)
        op.claim("OP1")
        assert op.state()["header"]["mode"] == "engineering"
        assert op.start_unit("SIM000001")[0] == 200   # not production
        s = op.wait(lambda s: s["state"] == "done", "the engineering run")
        (unit,) = s["units"]
        assert (unit["verdict"], unit["mode"]) == ("PASS", "engineering"), unit["reason"]
        assert s["shift"]["units"] == 0 and s["shift"]["counts"]["PASS"] == 1     # counted, never in yield


# -- the operator texts ----------------------------------------------------------------------

def test_every_shipped_language_has_every_text_the_page_uses():
    import re

    from compass_eol.common.catalogue import LANGUAGES
    from compass_eol.panel.i18n import FOLDER, catalogue
    static = FOLDER.parent
    page = (static / "index.html").read_text(encoding="utf-8")
    code = "".join(f.read_text(encoding="utf-8") for f in sorted(static.glob("*.js")))
    used = set(re.findall(r'data-i18n="([^"]+)"', page)) | set(re.findall(r'\bt\("([a-z_]+\.[a-z_]+)"', code))
    used |= set(re.findall(r'flash\("([a-z_.]+)"', code)) | set(re.findall(r'"((?:plot|down|device)\.[a-z_]+)"', code))
    assert sorted(p.stem for p in FOLDER.glob("*.json")) == sorted(LANGUAGES)
    english = catalogue("en")
    assert used <= set(english), sorted(used - set(english))
    for lang in LANGUAGES:
        assert set(catalogue(lang)) == set(english), lang
        for k, v in catalogue(lang).items():            # the same placeholders in every language
            assert set(re.findall(r"{(\w+)}", v)) == set(re.findall(r"{(\w+)}", english[k])), (lang, k)


def test_the_operators_instruction_for_a_fixture_fault_names_the_device_in_words():
    from compass_eol.panel.down import alarm_words, instruction
    from compass_eol.stations.attention import Attention, Need
    a = Attention(Need.DRIVE_ALARM, "azimuth axis (device 1 on 127.0.0.1:42005)",
                  "azimuth axis (device 1 on 127.0.0.1:42005): drive alarm 0x30 (overload)", 0x30)
    assert instruction(a, alarm_words(a))["text"] == "call the technician: the turntable drive reports overload"
    silent = Attention(Need.DEVICE_SILENT, "reference on /dev/pts/4", "reference on /dev/pts/4: no reply")
    assert instruction(silent)["text"] == "call the technician: the reference module does not answer"


def test_a_fault_needs_a_person_only_when_it_is_the_fixtures():
    from compass_eol.fixture.errors import DeviceTimeoutError, EmergencyStopActive, HostStarvedError
    from compass_eol.fixture.modbus.axis import AxisAlarmError
    from compass_eol.stations.attention import Need, attention_of
    from compass_eol.stations.sequence import MotionMismatch
    estop = (0xE0,)
    assert attention_of(EmergencyStopActive("azimuth axis", "e-stop"), estop).need == Need.ESTOP
    assert attention_of(AxisAlarmError("pitch axis", 0xE0, "emergency stop"), estop).need == Need.ESTOP
    assert attention_of(AxisAlarmError("pitch axis", 0x40, "following error"), estop).code == 0x40
    assert attention_of(MotionMismatch("azimuth axis", "stuck or slipping"), estop).need == Need.AXIS_STUCK
    assert attention_of(DeviceTimeoutError("reference on /dev/pts/3", "no reply"), estop).need == Need.DEVICE_SILENT
    assert attention_of(HostStarvedError("reference on /dev/pts/3", "late: host busy"), estop) is None
    assert attention_of(DeviceTimeoutError("compass on /dev/pts/5", "no reply"), estop) is None   # the unit's
    assert attention_of(ValueError("a bug"), estop) is None


def _tls_station(tmp_path) -> Path:
    """The simulated station serving HTTPS with a certificate made for the test (it names localhost)."""
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj",
                    "/CN=localhost", "-keyout", str(tmp_path / "panel.key"), "-out", str(tmp_path / "panel.crt")],
                   check=True, capture_output=True, timeout=60)
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text().replace("serial_from_unit = true", 'serial_from_unit = true\n'
                                                   'tls_cert = "panel.crt"\ntls_key = "panel.key"'))
    return station


def _tls_open(tmp_path, url: str):
    import ssl
    ctx = ssl.create_default_context(cafile=str(tmp_path / "panel.crt"))
    ctx.check_hostname = False                                  # the test certificate names localhost
    return urllib.request.urlopen(url.replace("127.0.0.1", "localhost"), context=ctx, timeout=10)


def test_the_panel_serves_https_with_the_certificate_and_key_of_the_station_config(tmp_path):
    proc, url = _start_panel(tmp_path, "--bind", "127.0.0.1:0", station=_tls_station(tmp_path))
    try:
        assert url.startswith("https://127.0.0.1:")
        with _tls_open(tmp_path, url + "api/state") as r:
            assert json.loads(r.read())["header"]["station"] == "SIM-01"
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err


@pytest.mark.slow
def test_https_answers_carry_strict_transport_security_and_plain_http_answers_do_not(tmp_path):
    proc, url = _start_panel(tmp_path, "--bind", "127.0.0.1:0", station=_tls_station(tmp_path))
    try:
        for path in ("", "api/state", "static/panel.js"):
            with _tls_open(tmp_path, url + path) as r:
                assert r.headers["Strict-Transport-Security"] == "max-age=31536000", path
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=60)
    with PanelThread(STATION, QUICK, tmp_path / "plain") as p:
        with urllib.request.urlopen(p.url, timeout=10) as r:
            assert r.status == 200 and "Strict-Transport-Security" not in r.headers
            assert r.headers["X-Frame-Options"] == "DENY"       # the other security headers are there


def test_a_station_gives_both_tls_files_or_neither(tmp_path):
    from compass_eol.stations.config import ConfigError, load_station
    station = tmp_path / "station.toml"
    station.write_text(STATION.read_text().replace("serial_from_unit = true", 'tls_cert = "panel.crt"'))
    with pytest.raises(ConfigError, match="panel.tls_key: give both tls_cert and tls_key"):
        load_station(station)
