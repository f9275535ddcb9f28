"""Device plugins by entry point (docs/plugins.md): the shipped devices through the same door as a factory's.

A factory's plugin here is a real distribution on the path: a ``*.dist-info`` folder with its METADATA and
entry_points.txt beside its module, found by importlib.metadata as an installed one is.
"""

from __future__ import annotations

import dataclasses
import json
import os
import uuid

import pytest

from compass_eol.fixture import plugins
from compass_eol.fixture.modbus.profile import ProfileError, installed_profiles, load_profile
from compass_eol.stations.config import ConfigError, load_station

from .helpers import ROOT, cli, edited, own_err

STATION = ROOT / "compass_eol" / "stations" / "sim.toml"
SHIPPED_COMPASS = "compass_eol.fixture.compass.driver"


def distribution(root, package: str, module_text: str, entry_points: dict[str, dict[str, str]], files=None) -> str:
    """Install ``package`` 0.1 into ``root`` (a folder on the path): its module (a fresh name, so no test sees
    another's) and its entry points, ``{group: {name: "attribute"}}`` of that module. Returns the module's name."""
    module = f"acme_{uuid.uuid4().hex[:8]}"
    (root / f"{module}.py").write_text(module_text)
    for name, text in (files or {}).items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    info = root / f"{package.replace('-', '_')}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {package}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("".join(
        f"[{group}]\n" + "".join(f"{name} = {module}:{attr}\n" for name, attr in names.items()) + "\n"
        for group, names in entry_points.items()))
    return module


#: A factory's compass plugin that speaks the shipped protocol under its own name (so it runs on the simulator).
ACME_COMPASS = f"""
from compass_eol.fixture.plugins import CompassPlugin
from {SHIPPED_COMPASS} import PLUGIN as SHIPPED
PLUGIN = CompassPlugin(SHIPPED.open, "ACME X1 (the compass-eol protocol under ACME's name)", transports=("serial",),
                       twin=SHIPPED.twin)
NO_TWIN = CompassPlugin(SHIPPED.open, "no twin", transports=("serial",))
OTHER_TWIN = CompassPlugin(SHIPPED.open, "another twin", transports=("serial",), twin="json:JSONDecoder")
REFERENCE_TWIN = CompassPlugin(SHIPPED.open, "a reference's twin", transports=("serial",),
                               twin="compass_eol.sim.vn100:VN100Sim")
NOT_A_PLUGIN = "a string"
from compass_eol.fixture.plugins import ModelKind, UnitHolds
STATIC = CompassPlugin(SHIPPED.open, "ACME S1: holds the static model only", transports=("serial",),
                       twin=SHIPPED.twin, holds=UnitHolds(ModelKind.STATIC, number_format="float32", block_bytes=60))
SHORT = CompassPlugin(SHIPPED.open, "ACME D1: a dynamic model of orders 1, 1", transports=("serial",),
                      twin=SHIPPED.twin, holds=UnitHolds(ModelKind.DYNAMIC, max_p=1, max_q=1))
class Forgetful:
    # a driver that forgot two members of the contract
    def __init__(self, inner):
        self._inner = inner
    def __getattr__(self, name):
        if name in ("settled_info", "read_params"):
            raise AttributeError(name)
        return getattr(self._inner, name)
FORGETFUL = CompassPlugin(lambda cfg, name, buses: Forgetful(SHIPPED.open(cfg, name, buses)), "forgets",
                          transports=("serial",), twin=SHIPPED.twin)
class Moody(Forgetful):
    # a driver whose identify raises what no device error is
    def __getattr__(self, name):
        if name == "identify":
            def identify():
                raise RuntimeError("zeta firmware too old")
            return identify
        return getattr(self._inner, name)
from compass_eol.sim.twin import SerialTwin
class FaultyTwin(SerialTwin):
    def receive(self, data, now):
        raise KeyError("no such command")
    def tick(self, now):
        return []
class TextTwin(FaultyTwin):
    def receive(self, data, now):
        return "OK"
FAULTY = CompassPlugin(SHIPPED.open, "its twin raises", transports=("serial",), twin=__name__ + ":FaultyTwin")
TEXT = CompassPlugin(SHIPPED.open, "its twin answers text", transports=("serial",), twin=__name__ + ":TextTwin")
MOODY = CompassPlugin(lambda cfg, name, buses: Moody(SHIPPED.open(cfg, name, buses)), "moody",
                      transports=("serial",), twin=SHIPPED.twin)
BAD_HOLDS = CompassPlugin(SHIPPED.open, "holds said as text", transports=("serial",), holds="static")
HUGE_ORDER = CompassPlugin(SHIPPED.open, "an order too high", transports=("serial",),
                           holds=UnitHolds(max_q=10 ** 100))
TEXT_SIZE = CompassPlugin(SHIPPED.open, "a size as text", transports=("serial",), holds=UnitHolds(block_bytes="big"))
"""


@pytest.fixture
def site(tmp_path, monkeypatch):
    """A folder on this process's path and on its subprocesses' PYTHONPATH, where distributions are installed."""
    root = tmp_path / "site"
    root.mkdir()
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")])))
    return root


def _station(tmp_path, protocol: str, transport: str = "serial"):
    return edited(tmp_path, STATION, "station.toml", **{
        '[compass]\ntransport = "serial"': f'[compass]\ntransport = "{transport}"\nprotocol = "{protocol}"'})


def test_the_shipped_devices_are_the_first_plugins_of_their_groups():
    by_kind = {kind: {e.name: e for e in plugins.entries(kind)} for kind in plugins.GROUPS}
    assert by_kind["compass"]["compass-eol"].package == "compass-eol"
    assert isinstance(plugins.find("compass", "compass-eol"), plugins.CompassPlugin)
    assert isinstance(plugins.find("reference", "vn100"), plugins.ReferencePlugin)
    assert {"oriental_az", "leadshine_pr"} <= set(installed_profiles())
    cfg = load_station(STATION).fixture
    assert (cfg.compass.protocol, cfg.reference.family) == ("compass-eol", "vn100")


def test_a_station_naming_a_plugin_not_installed_is_refused_naming_the_key_and_what_is(tmp_path):
    with pytest.raises(ConfigError, match=r"station.toml: compass.protocol: compass plugin 'acme-x9' is not "
                                          r"installed \(installed: compass-eol;"):
        load_station(_station(tmp_path, "acme-x9"))
    r = cli("run", "--station", _station(tmp_path, "acme-x9"), "--recipe", "quick")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "acme-x9" in r.stderr, r.stderr


def test_a_broken_plugin_is_one_line_naming_it_and_its_package(site, tmp_path):
    distribution(site, "acme-broken", "raise ImportError('acme_sdk is not installed')",
                 {"compass_eol.compass": {"acme-x1": "PLUGIN"}})
    with pytest.raises(ConfigError, match=r"compass plugin 'acme-x1' of package acme-broken 0.1 does not load "
                                          r"\(.*\): ImportError: acme_sdk is not installed"):
        load_station(_station(tmp_path, "acme-x1"))
    r = cli("plugins")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "REFUSED" in r.stdout and "acme-broken 0.1" in r.stdout and "acme_sdk is not installed" in r.stdout
    shipped = sum(len(plugins.entries(kind)) for kind in plugins.GROUPS)
    assert f"1 of {shipped} would be refused" in r.stderr, r.stderr


def test_an_entry_that_is_not_a_plugin_of_its_kind_is_refused(site):
    distribution(site, "acme-wrong", ACME_COMPASS, {"compass_eol.compass": {"acme-x1": "NOT_A_PLUGIN"},
                                                    "compass_eol.reference": {"acme-ref": "PLUGIN"}})
    with pytest.raises(plugins.PluginError, match=r"acme-wrong 0.1: acme_\w+:NOT_A_PLUGIN is a str, not a compass"):
        plugins.find("compass", "acme-x1")
    with pytest.raises(plugins.PluginError, match=r"is a CompassPlugin, not a reference plugin"):
        plugins.find("reference", "acme-ref")


def test_a_name_two_packages_declare_is_refused_naming_both(site, tmp_path):
    distribution(site, "acme-clash", ACME_COMPASS, {"compass_eol.compass": {"compass-eol": "PLUGIN"}})
    with pytest.raises(ConfigError, match=r"compass.protocol: compass plugin 'compass-eol' is declared by 2 "
                                          r"packages: acme-clash, compass-eol"):
        load_station(STATION)
    listed = json.loads(cli("plugins", "--json").stdout)
    assert [p["ok"] for p in listed if p["name"] == "compass-eol" and p["kind"] == "compass"] == [False, False]


def test_a_transport_the_plugin_does_not_speak_is_refused(site, tmp_path):
    distribution(site, "acme-serial", ACME_COMPASS, {"compass_eol.compass": {"acme-x1": "PLUGIN"}})
    station = _station(tmp_path, "acme-x1", transport="can")
    with pytest.raises(ConfigError, match=r"compass.transport: 'can': compass plugin 'acme-x1' speaks serial"):
        load_station(station)


@pytest.mark.parametrize("attr, message", [
    ("NO_TWIN", r"compass plugin 'acme-x1' brings no simulated twin"),
    ("OTHER_TWIN", r"compass plugin 'acme-x1': its simulated twin json:JSONDecoder is not one this simulator can "
                   r"host yet"),
    ("REFERENCE_TWIN", r"its simulated twin compass_eol.sim.vn100:VN100Sim is not one this simulator can host yet "
                       r"\(for a compass: compass_eol.sim.firmware:CompassFirmware, or a subclass of "
                       r"compass_eol.sim.twin:SerialTwin\)"),
])
def test_the_simulator_refuses_a_plugin_whose_twin_it_cannot_host(site, tmp_path, attr, message):
    from compass_eol.sim.fixture import SimulatedFixture
    distribution(site, "acme-twins", ACME_COMPASS, {"compass_eol.compass": {"acme-x1": attr}})
    with pytest.raises(plugins.PluginError, match=message):
        SimulatedFixture(load_station(_station(tmp_path, "acme-x1")).fixture)


@pytest.mark.sim
def test_a_factory_plugin_runs_a_unit_and_the_record_names_it(site, tmp_path):
    distribution(site, "acme-compass", ACME_COMPASS, {"compass_eol.compass": {"acme-x1": "PLUGIN"}})
    listed = cli("plugins")
    assert listed.returncode == 0 and "acme-x1" in listed.stdout and "acme-compass 0.1" in listed.stdout
    r = cli("run", "--station", _station(tmp_path, "acme-x1"), "--recipe", "quick", "--time-scale", 40,
            "--data-dir", tmp_path / "data")
    assert r.returncode == 0, r.stderr
    (record,) = (tmp_path / "data").glob("*/*/record.json")
    fixture = json.loads(record.read_text())["fixture"]
    assert fixture["compass"]["plugin"] == {"name": "acme-x1", "package": "acme-compass", "version": "0.1"}
    assert fixture["reference"]["plugin"]["name"] == "vn100"


def test_a_unit_that_holds_only_the_static_model_is_fitted_it_and_the_record_says_so(site, tmp_path):
    """A dynamic recipe on a unit whose plugin says it holds only the static model: the multi-position fit, written
    as the block of orders 0, 0 the unit then holds; a dynamic model of higher orders than a unit holds is refused
    before anything moves, naming the recipe key, the plugin and what it holds."""
    distribution(site, "acme-compass", ACME_COMPASS, {"compass_eol.compass": {
        "acme-s1": "STATIC", "acme-d1": "SHORT", "acme-bad": "BAD_HOLDS", "acme-huge": "HUGE_ORDER",
        "acme-size": "TEXT_SIZE"}})
    r = cli("run", "--station", _station(tmp_path, "acme-s1"), "--recipe", "quick", "--time-scale", 40,
            "--data-dir", tmp_path / "data")
    assert r.returncode in (0, 1), r.stdout + r.stderr
    (record,) = (tmp_path / "data").glob("*/*/record.json")
    doc = json.loads(record.read_text())
    assert doc["fixture"]["compass"]["holds"]["model"] == "static" and "max_p" not in doc["fixture"]["compass"]["holds"]
    assert doc["params"]["method"] == "multiposition" and doc["params"]["committed"] is True, doc["params"]
    assert "static" in cli("plugins").stdout.split("acme-s1")[1].splitlines()[0]
    r = cli("run", "--station", _station(tmp_path, "acme-d1"), "--recipe", "quick", "--data-dir", tmp_path / "d1")
    assert r.returncode == 2 and "calibration.p = 2, q = 1: the units of compass plugin 'acme-d1'" in r.stderr
    assert "up to p = 1, q = 1" in r.stderr and not (tmp_path / "d1").exists(), r.stderr
    with pytest.raises(plugins.PluginError, match="its holds must be a compass_eol.fixture.plugins.UnitHolds, not a "
                                                  "str"):
        plugins.find("compass", "acme-bad")
    with pytest.raises(plugins.PluginError, match=r"its holds.max_q must be a whole number from 0 to 16, not '1000"):
        plugins.find("compass", "acme-huge")
    with pytest.raises(plugins.PluginError, match=r"its holds.block_bytes must be a whole number from 0 to 1048576, "
                                                  r"not 'big'"):
        plugins.find("compass", "acme-size")


def test_a_drive_profiles_plugin_adds_its_folder_and_a_name_twice_must_be_a_path(site):
    oriental = (ROOT / "compass_eol" / "fixture" / "profiles" / "oriental_az.toml").read_text()
    distribution(site, "acme-drives", "import pathlib\nPROFILES = pathlib.Path(__file__).parent / 'acme_profiles'\n",
                 {"compass_eol.drive_profiles": {"acme": "PROFILES"}},
                 files={"acme_profiles/acme_az.toml": oriental, "acme_profiles/oriental_az.toml": oriental})
    assert load_profile("acme_az").fields["position"]
    with pytest.raises(ProfileError, match=r"oriental_az: a profile of that name is shipped by drive_profiles "
                                           r"plugin 'acme' of package acme-drives 0.1 and .*compass-eol"):
        load_profile("oriental_az")
    assert load_profile(site / "acme_profiles" / "oriental_az.toml").fields["position"]
    # the record names where each axis's profile came from, and its text's hash
    import hashlib

    from compass_eol.fixture.modbus.profile import profile_source
    digest = hashlib.sha256(oriental.encode()).hexdigest()
    assert profile_source("acme_az") == {"plugin": {"name": "acme", "package": "acme-drives", "version": "0.1"},
                                         "file": "acme_az.toml", "sha256": digest}
    mine = site / "mine.toml"
    mine.write_text(oriental.replace("oriental", "mine"))
    assert profile_source(mine) == {"path": str(mine), "sha256": hashlib.sha256(mine.read_bytes()).hexdigest()}


#: Plugins that misbehave the ways a factory's first try does.
ROGUE = f"""
import sys
from compass_eol.fixture.plugins import CompassPlugin
from {SHIPPED_COMPASS} import PLUGIN as SHIPPED
def raising(cfg, name, can_buses):
    raise RuntimeError("ACME driver: dongle not found")
def exiting(cfg, name, can_buses):
    sys.exit(0)
OPEN_RAISES = CompassPlugin(raising, "raises", transports=("serial",), twin=SHIPPED.twin)
OPEN_EXITS = CompassPlugin(exiting, "exits", transports=("serial",), twin=SHIPPED.twin)
OPEN_TEXT = CompassPlugin("not callable", "text", transports=("serial",))
TRANSPORT_TEXT = CompassPlugin(SHIPPED.open, "text", transports="serial")
print("ACME driver v1 loaded, debug on")
"""


def test_a_plugin_that_exits_or_prints_at_import_is_refused_and_json_stays_json(site, tmp_path):
    distribution(site, "acme-exit", "import sys\nsys.exit(0)\n", {"compass_eol.compass": {"acme-exit": "PLUGIN"}})
    distribution(site, "acme-chatty", ROGUE, {"compass_eol.compass": {"acme-chatty": "OPEN_RAISES"}})
    with pytest.raises(plugins.PluginError, match=r"'acme-exit' of package acme-exit 0.1 does not load .*SystemExit"):
        plugins.find("compass", "acme-exit")
    r = cli("plugins", "--json")
    listed = {p["name"]: p for p in json.loads(r.stdout)}          # the chatty plugin's print is on stderr
    assert r.returncode == 2 and not listed["acme-exit"]["ok"] and listed["acme-chatty"]["ok"], r.stdout
    assert "ACME driver v1 loaded" in r.stderr
    r = cli("run", "--station", _station(tmp_path, "acme-exit"), "--recipe", "quick")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "acme-exit" in r.stderr, r.stderr


@pytest.mark.parametrize("attr, message", [
    ("OPEN_RAISES", r"compass: compass plugin 'acme-rogue' of package acme-rogue 0.1 could not open it: "
                    r"RuntimeError: ACME driver: dongle not found"),
    ("OPEN_EXITS", r"could not open it: SystemExit: 0"),
])
def test_a_plugin_whose_open_fails_is_the_devices_error_naming_the_plugin(site, attr, message):
    from compass_eol.fixture.errors import DeviceInitError
    distribution(site, "acme-rogue", ROGUE, {"compass_eol.compass": {"acme-rogue": attr}})
    cfg = dataclasses.replace(load_station(STATION).fixture.compass, protocol="acme-rogue")
    with pytest.raises(DeviceInitError, match=message):
        plugins.open_compass(cfg)


@pytest.mark.parametrize("attr, message", [
    ("OPEN_TEXT", r"its open is a str, not something to call"),
    ("TRANSPORT_TEXT", r"its transports must be a tuple of 'serial' and/or 'can', not 'serial'"),
])
def test_a_plugin_with_malformed_fields_is_refused_when_loaded(site, attr, message):
    distribution(site, "acme-malformed", ROGUE, {"compass_eol.compass": {"acme-malformed": attr}})
    with pytest.raises(plugins.PluginError, match=message):
        plugins.find("compass", "acme-malformed")


@pytest.mark.sim
def test_a_station_with_a_twin_the_simulator_cannot_host_is_refused_before_a_process_starts(site, tmp_path):
    from compass_eol.sim.process import for_station
    distribution(site, "acme-twinless", ACME_COMPASS, {"compass_eol.compass": {"acme-x1": "NO_TWIN"}})
    st = load_station(_station(tmp_path, "acme-x1"))
    sim = for_station(st.fixture, st.sim)
    with pytest.raises(plugins.PluginError, match=r"brings no simulated twin"):
        sim.start()
    assert sim.pid is None                                              # nothing was spawned


def test_a_broken_profile_plugin_does_not_refuse_stations_that_do_not_use_it(site):
    distribution(site, "acme-gone", "import pathlib\nGONE = pathlib.Path('/nonexistent/acme_profiles')\n",
                 {"compass_eol.drive_profiles": {"acme-gone": "GONE"}})
    assert load_station(ROOT / "compass_eol" / "stations" / "sim4.toml").fixture.axes   # leadshine_pr, oriental_az
    with pytest.raises(ProfileError, match=r"acme_az: no such profile \(installed: .*; not loaded: drive_profiles "
                                           r"plugin 'acme-gone' of package acme-gone 0.1: .*its profile folder "):
        load_profile("acme_az")
    by_name = {(p.entry.kind, p.entry.name): p for p in plugins.survey()}
    assert "is not a folder" in by_name["drive_profiles", "acme-gone"].problem


def test_plugins_names_both_folders_that_ship_a_profile_of_one_name(site):
    oriental = (ROOT / "compass_eol" / "fixture" / "profiles" / "oriental_az.toml").read_text()
    distribution(site, "acme-twice", "import pathlib\nTWICE = pathlib.Path(__file__).parent / 'twice'\n",
                 {"compass_eol.drive_profiles": {"acme-twice": "TWICE"}}, files={"twice/oriental_az.toml": oriental})
    by_name = {(p.entry.kind, p.entry.name): p for p in plugins.survey()}
    assert "'oriental_az' is shipped by 2 plugins" in by_name["drive_profiles", "acme-twice"].problem
    assert "'oriental_az' is shipped by 2 plugins" in by_name["drive_profiles", "compass-eol"].problem


@pytest.mark.sim
def test_doctor_names_a_compass_whose_plugin_cannot_open_it_and_checks_the_rest(site, tmp_path):
    distribution(site, "acme-rogue", ROGUE, {"compass_eol.compass": {"acme-rogue": "OPEN_RAISES"}})
    log_file = tmp_path / "doctor.log"
    r = cli("doctor", "--station", _station(tmp_path, "acme-rogue"), "--log-file", log_file, cwd=tmp_path)
    assert r.returncode == 3 and "internal error" not in r.stderr, r.stdout + r.stderr
    bad = [line for line in r.stdout.splitlines() if "NOT READY" in line]
    assert bad == ["compass: NOT READY: compass plugin 'acme-rogue' of package acme-rogue 0.1 could not open it: "
                   "RuntimeError: ACME driver: dongle not found"], r.stdout
    assert "azimuth axis" in r.stdout and "reference (VN-100)" in r.stdout
    assert "compass-eol doctor: NOT READY: 1 of" in log_file.read_text()          # the verdict is logged too


@pytest.mark.sim
def test_a_driver_that_leaves_out_part_of_the_contract_or_raises_its_own_errors_is_its_plugins_failure(site, tmp_path):
    """A driver without members the station calls is refused as it is opened, naming them; one that raises what is
    not a device error is the plugin's failure in that call, named, never an internal error: the run is an ERROR
    (exit 3) and doctor says NOT READY for that device and checks the others."""
    distribution(site, "acme-compass", ACME_COMPASS, {"compass_eol.compass": {"acme-f1": "FORGETFUL",
                                                                               "acme-m1": "MOODY"}})
    r = cli("conformance", "--compass", "acme-f1", "--sim", "--time-scale", "5")
    assert r.returncode == 3 and len(own_err(r)) == 1, r.stdout + r.stderr
    assert ("compass plugin 'acme-f1' of package acme-compass 0.1: its driver has no read_params, settled_info"
            in r.stderr), r.stderr
    run = cli("run", "--station", _station(tmp_path, "acme-m1"), "--recipe", "quick", "--time-scale", 40,
              "--data-dir", tmp_path / "d")
    assert run.returncode == 3 and "internal error" not in run.stdout + run.stderr, run.stdout + run.stderr
    assert ("compass plugin 'acme-m1' of package acme-compass 0.1 failed in identify(): RuntimeError: zeta firmware "
            "too old") in run.stdout, run.stdout
    doctor = cli("doctor", "--station", _station(tmp_path, "acme-m1"))
    assert doctor.returncode == 3 and "internal error" not in doctor.stderr, doctor.stdout + doctor.stderr
    bad = [ln for ln in doctor.stdout.splitlines() if "NOT READY" in ln]
    assert len(bad) == 1 and bad[0].startswith("compass on ") and "failed in identify()" in bad[0], doctor.stdout


@pytest.mark.sim
@pytest.mark.parametrize("attr, said", [("FAULTY", "receive() raised KeyError: 'no such command'"),
                                        ("TEXT", "receive() returned str, not a list of bytes")])
def test_a_twin_that_raises_or_answers_wrongly_is_said_once_by_name_and_falls_silent(site, attr, said):
    distribution(site, "acme-twins", ACME_COMPASS, {"compass_eol.compass": {"acme-t1": attr}})
    r = cli("conformance", "--compass", "acme-t1", "--sim", "--time-scale", "5")
    assert r.returncode == 3, r.stdout + r.stderr
    errors = [ln for ln in r.stderr.splitlines() if "its compass twin" in ln]
    assert len(errors) == 1 and f"{attr.title()}Twin failed: {said}; it answers nothing" in errors[0], r.stderr
    assert "Traceback" not in r.stderr, r.stderr
