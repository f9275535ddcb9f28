"""Device plugins by entry point (docs/plugins.md): the shipped devices through the same door as a factory's.

A factory's plugin here is a real distribution on the path: a ``*.dist-info`` folder with its METADATA and
entry_points.txt beside its module, found by importlib.metadata as an installed one is.
"""

from __future__ import annotations

import json
import os
import uuid

import pytest

from compass_eol.fixture import plugins
from compass_eol.fixture.modbus.profile import ProfileError, installed_profiles, load_profile
from compass_eol.stations.config import ConfigError, load_station

from .helpers import ROOT, cli, edited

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
NOT_A_PLUGIN = "a string"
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
    assert "1 of 4 would be refused" in r.stderr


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
