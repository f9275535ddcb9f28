"""The layout is the architecture (docs/architecture.md): one import name, rooms that import downward only,
the command line the only room that parses arguments."""

import ast
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "compass_eol"
#: Bottom to top: a room may import its own modules and any room before it, never one after it.
ROOMS = ("common", "calibration", "fixture", "sim", "recipes", "results", "quality", "stations", "bench", "panel",
         "cli")


def _room(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0] if len(rel.parts) > 1 else ""


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in ``path``, relative ones resolved."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = ["compass_eol", *path.relative_to(PACKAGE).parts[:-1]]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = pkg[:len(pkg) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out += [(node.lineno, f"{mod}.{a.name}" if not node.module else mod) for a in node.names]
    return out


def _modules():
    return sorted(p for p in PACKAGE.rglob("*.py"))


def test_rooms_import_downward_only():
    upward = []
    for path in _modules():
        mine = _room(path)
        for line, mod in _imports(path):
            parts = mod.split(".")
            if parts[0] != "compass_eol" or len(parts) < 2 or parts[1] not in ROOMS or not mine:
                continue
            if ROOMS.index(parts[1]) > ROOMS.index(mine):
                upward.append(f"{path.relative_to(ROOT)}:{line}: {mine} imports {mod}")
    assert not upward, "\n".join(upward)


def test_every_package_is_a_room():
    found = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert found == set(ROOMS)


def test_only_the_command_line_parses_arguments():
    parsing = [f"{p.relative_to(ROOT)}:{line}" for p in _modules() if _room(p) != "cli"
               for line, mod in _imports(p) if mod == "argparse"]
    parsing += [str(p.relative_to(ROOT)) for p in _modules() if _room(p) != "cli" and "sys.argv" in p.read_text()]
    assert not parsing, parsing


def test_the_wheel_installs_one_top_level_package(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(tmp_path), str(ROOT)],
                   check=True, capture_output=True, timeout=600)
    (wheel,) = tmp_path.glob("compass_eol-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert tops == {"compass_eol"}, tops
    for shipped in ("compass_eol/stations/sim.toml", "compass_eol/stations/sim4.toml",
                    "compass_eol/recipes/five_pose.toml", "compass_eol/fixture/profiles/oriental_az.toml",
                    "compass_eol/panel/static/index.html"):
        assert shipped in names, shipped
