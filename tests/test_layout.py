"""The layout is the architecture (docs/architecture.md): one import name, rooms that import only what their row
of the doc's table says, no import circle at import time, every module named in the doc, the command line the
only room that parses arguments.

The rooms and what each may import are read from docs/architecture.md's table ("The rooms, bottom to top"), so
the doc and this test cannot say different things."""

import ast
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "compass_eol"
ARCHITECTURE = ROOT / "docs" / "architecture.md"
#: Calls that import the module their first argument names.
IMPORTING_CALLS = ("import_module", "__import__")
#: Import circles known and left for now, each the set of its modules' dotted names. None today: an entry is
#: for a circle among modules another change is rewriting, with a comment naming that change; the test fails
#: when a listed circle is gone, so the entry goes with it.
KNOWN_CIRCLES: set[frozenset[str]] = set()


def _section(doc: str, title: str) -> str:
    """The text of ``doc``'s section headed ``title`` (## or ###), up to the next heading of its level or above."""
    m = re.search(rf"^(#+) {re.escape(title)}\s*$", doc, re.M)
    assert m, f"docs/architecture.md has no section {title!r}"
    end = re.compile(rf"^#{{1,{len(m.group(1))}}} ", re.M).search(doc, m.end())
    return doc[m.end():end.start() if end else len(doc)]


def room_table(doc: str | None = None) -> dict[str, set[str]]:
    """Each room (bottom to top, as the table lists them) and the rooms its last column says it may import."""
    doc = ARCHITECTURE.read_text(encoding="utf-8") if doc is None else doc
    rows = [ln for ln in _section(doc, "The rooms, bottom to top").splitlines() if ln.startswith("| `")]
    table: dict[str, set[str]] = {}
    for ln in rows:
        cells = [c.strip() for c in ln.strip().strip("|").split("|")]
        room = re.fullmatch(r"`(\w+)/`", cells[0])
        assert room, f"docs/architecture.md: a row's first cell is not a room (`name/`): {cells[0]!r}"
        last = cells[-1]
        names = re.findall(r"`(\w+)`", last)
        plain = last == "none" or re.fullmatch(r"`\w+`(, `\w+`)*", last)
        assert plain, (f"docs/architecture.md: {room.group(1)}'s imports must be a list of rooms (`common`, "
                       f"`calibration`) or none, not {last!r}")
        unknown = [n for n in names if n not in table]
        assert not unknown, (f"docs/architecture.md: {room.group(1)} may import {unknown}, not a room of an "
                             "earlier row (the table is bottom to top: a room imports only rooms below it)")
        table[room.group(1)] = set(names)
    assert table, "docs/architecture.md: no rows in the rooms' table"
    return table


def _room(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0] if len(rel.parts) > 1 else ""


def _dotted(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py"))


MODULES = {_dotted(p): p for p in _modules()}


def _called(node: ast.Call) -> str:
    f = node.func
    return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""


def _resolved(path: Path, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The absolute modules ``node`` imports (``from a import b``: a.b where b is a module, else a)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    pkg = _dotted(path).split(".") if path.name == "__init__.py" else _dotted(path).split(".")[:-1]
    base = pkg[:len(pkg) - node.level + 1] if node.level else []
    mod = ".".join(base + ([node.module] if node.module else []))
    return [f"{mod}.{a.name}" if f"{mod}.{a.name}" in MODULES else mod for a in node.names]


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every import anywhere in ``path`` (in functions and ``if TYPE_CHECKING:``
    too), relative ones resolved, and of every string that is the dotted name of a module of the package."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out += [(node.lineno, m) for m in _resolved(path, node)]
        elif isinstance(node, ast.Constant) and node.value in MODULES and node.value != "compass_eol":
            # a string naming a module of the package (``importlib.import_module("compass_eol.cli.run")``,
            # ``resources.files("compass_eol.stations")``) imports it as surely as an import statement does
            out.append((node.lineno, node.value))
    return out


def _unnamed_imports(path: Path) -> list[int]:
    """Lines of ``import_module(x)`` / ``__import__(x)`` calls whose module is not written out (nobody can say
    which room they reach)."""
    return [n.lineno for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"))) if isinstance(n, ast.Call)
            and _called(n) in IMPORTING_CALLS and not (n.args and isinstance(n.args[0], ast.Constant))]


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _eager(body: list[ast.stmt]):
    """The import statements and importing calls ``body`` runs when its module is imported: at module level and
    in class bodies, in if/try/with/for blocks, never in a function, never under ``if TYPE_CHECKING:``."""
    for node in body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
            continue
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            yield from _eager(node.orelse)
            continue
        for sub in ast.iter_child_nodes(node):
            if isinstance(sub, ast.Call) and _called(sub) in IMPORTING_CALLS:
                yield sub
        for field in ("body", "orelse", "finalbody"):
            yield from _eager(getattr(node, field, None) or [])
        for handler in getattr(node, "handlers", None) or []:
            yield from _eager(handler.body)
        for case in getattr(node, "cases", None) or []:
            yield from _eager(case.body)


def eager_graph() -> dict[str, set[str]]:
    """Module -> the package's modules importing it runs at once (a.b.c also runs a.b's __init__; a module's own
    packages are already being imported, so they are no edge)."""
    graph: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        targets = []
        for node in _eager(ast.parse(path.read_text(encoding="utf-8")).body):
            if isinstance(node, ast.Call):
                arg = node.args[0] if node.args else None
                targets += [arg.value] if isinstance(arg, ast.Constant) and isinstance(arg.value, str) else []
            else:
                targets += _resolved(path, node)
        edges = set()
        for t in targets:
            parts = t.split(".")
            for i in range(1, len(parts) + 1):
                m = ".".join(parts[:i])
                if m in MODULES and m != name and not name.startswith(m + "."):
                    edges.add(m)
        graph[name] = edges
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Each import circle of ``graph`` (a strongly connected set of two or more modules), as one path round it."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(v: str) -> None:            # Tarjan; the package's depth is far inside the recursion limit
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            scc = set()
            while True:
                w = stack.pop()
                scc.add(w)
                if w == v:
                    break
            if len(scc) > 1:
                found.append(_path_round(graph, scc))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _path_round(graph: dict[str, set[str]], scc: set[str]) -> list[str]:
    """One path from the set's first module back to itself, inside the set."""
    start = min(scc)
    seen, todo = {start: [start]}, [start]
    while todo:
        v = todo.pop(0)
        for w in sorted(graph[v] & scc):
            if w == start:
                return seen[v] + [start]
            if w not in seen:
                seen[w] = seen[v] + [w]
                todo.append(w)
    raise AssertionError(scc)


def test_rooms_import_only_their_row():
    table = room_table()
    outside, unnamed = [], []
    for path in _modules():
        mine = _room(path)
        if not mine:
            continue
        where = path.relative_to(ROOT)
        unnamed += [f"{where}:{line}" for line in _unnamed_imports(path)]
        for line, mod in _imports(path):
            parts = mod.split(".")
            if parts[0] == "compass_eol" and len(parts) > 1 and parts[1] != mine and parts[1] in table \
                    and parts[1] not in table[mine]:
                outside.append(f"{where}:{line}: {mine} imports {mod} ({mine}'s row: "
                               f"{', '.join(sorted(table[mine])) or 'none'})")
    assert not outside, "imports outside the room's row of docs/architecture.md:\n" + "\n".join(outside)
    assert not unnamed, f"a module imported by a name not written out (which room is it?): {unnamed}"


def test_each_row_lists_only_what_the_room_imports():
    """A row that allows more than its room imports says something untrue of the code (bench "imports the
    panel's board" while nothing of bench did)."""
    table = room_table()
    used: dict[str, set[str]] = {room: set() for room in table}
    for path in _modules():
        mine = _room(path)
        for _, mod in _imports(path):
            parts = mod.split(".")
            if mine and parts[0] == "compass_eol" and len(parts) > 1 and parts[1] not in ("", mine):
                used[mine].add(parts[1])
    stale = {room: sorted(table[room] - used[room]) for room in table if table[room] - used[room]}
    assert not stale, f"docs/architecture.md: rows naming rooms their room never imports: {stale}"


def test_every_package_is_a_room():
    found = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert found == set(room_table())


def test_no_import_circle_at_import_time():
    found = circles(eager_graph())
    new = [" -> ".join(c) for c in found if frozenset(c) not in KNOWN_CIRCLES]
    assert not new, "import circles (imports run at import time):\n" + "\n".join(new)
    gone = [sorted(k) for k in KNOWN_CIRCLES if k not in {frozenset(c) for c in found}]
    assert not gone, f"KNOWN_CIRCLES lists circles that are gone: {gone}"


def test_the_circle_check_sees_a_circle_and_ignores_type_checking_and_functions():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert circles(graph) == [["a", "b", "c", "a"]]
    tree = ast.parse("import x\nif TYPE_CHECKING:\n    import y\nelse:\n    import z\n"
                     "def f():\n    import w\nclass C:\n    import v\ntry:\n    import u\nexcept ImportError:\n"
                     "    import t\nimportlib.import_module('s')\n")
    names = [n.names[0].name if not isinstance(n, ast.Call) else n.args[0].value for n in _eager(tree.body)]
    assert names == ["x", "z", "v", "u", "t", "s"]


def test_a_row_not_a_list_of_rooms_is_refused():
    doc = ("## The rooms, bottom to top\n\n| room | holds | imports |\n|---|---|---|\n| `common/` | x | none |\n"
           "| `sim/` | y | `common` |\n| `cli/` | z | every room |\n")
    try:
        room_table(doc)
    except AssertionError as e:
        assert "every room" in str(e)
    else:
        raise AssertionError("'every room' read as a list of rooms")
    assert room_table(doc.replace("every room", "`common`, `sim`")) == {
        "common": set(), "sim": {"common"}, "cli": {"common", "sim"}}
    upward = doc.replace("| `sim/` | y | `common` |", "| `sim/` | y | `cli` |").replace("every room", "none")
    try:
        room_table(upward)
    except AssertionError as e:
        assert "not a room of an earlier row" in str(e)
    else:
        raise AssertionError("a room importing one above it was allowed")


def test_docs_architecture_names_every_module():
    """Each room's modules are listed under "The modules, room by room", in the room's own section, by their path
    inside the room (`fitjob.py`, `modbus/axis.py`); and the lists name no module that does not exist."""
    doc = _section(ARCHITECTURE.read_text(encoding="utf-8"), "The modules, room by room")
    missing, stale = [], []
    rooms = room_table()
    for room in rooms:
        text = _section(doc, f"`{room}/`")
        files = {str(p.relative_to(PACKAGE / room)) for p in (PACKAGE / room).rglob("*.py")
                 if p.name not in ("__init__.py", "__main__.py")}
        missing += [f"{room}/{f}" for f in sorted(files) if f"`{f}`" not in text]
        stale += [f"{room}/{f}" for f in re.findall(r"`([\w/]+\.py)`", text)     # another room's `calibration/x.py`
                  if f not in files and not (f.split("/")[0] in rooms and (PACKAGE / f).is_file())]
    assert not (missing or stale), (f"modules docs/architecture.md does not name in their room's list: {missing}; "
                                    f"modules it lists that do not exist: {stale}")


def test_only_the_command_line_parses_arguments():
    parsing = [f"{p.relative_to(ROOT)}:{line}" for p in _modules() if _room(p) != "cli"
               for line, mod in _imports(p) if mod == "argparse"]
    parsing += [str(p.relative_to(ROOT)) for p in _modules() if _room(p) != "cli" and "sys.argv" in p.read_text()]
    assert not parsing, parsing


def _test_module_imports(path: Path) -> list[str]:
    """Where ``path`` imports a test module (``test_*``), at any depth: ``from .test_x import y``, ``from . import
    test_x``, ``import tests.test_x``, ``import_module("tests.test_x")``."""
    def is_test(dotted: str | None) -> bool:
        return bool(dotted) and dotted.split(".")[-1].startswith("test_")

    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.ImportFrom):
            names = [node.module] if is_test(node.module) else \
                [a.name for a in node.names if is_test(f"{node.module or ''}.{a.name}")]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names if is_test(a.name)]
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None)) in \
                IMPORTING_CALLS and node.args and isinstance(node.args[0], ast.Constant):
            names = [node.args[0].value] if is_test(str(node.args[0].value)) else []
        else:
            continue
        found += [f"{path.relative_to(ROOT)}:{node.lineno} imports {n}" for n in names]
    return found


def test_no_test_module_imports_another():
    """What test modules share is in tests/helpers.py (functions, constants) or tests/conftest.py (fixtures), so
    a test module can be moved, split or run alone without taking another one's tests and fixtures with it."""
    found = [f for p in sorted((ROOT / "tests").glob("test_*.py")) for f in _test_module_imports(p)]
    assert not found, found


def test_the_test_import_check_sees_each_form_of_import(tmp_path, monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    p = tmp_path / "test_x.py"
    p.write_text("from .test_a import x\nfrom . import test_b, helpers\nimport tests.test_c\n"
                 "def f():\n    from .helpers import y\n    import importlib\n"
                 "    importlib.import_module('tests.test_d')\n")
    assert [f.split(" imports ")[1] for f in _test_module_imports(p)] == ["test_a", "test_b", "tests.test_c",
                                                                          "tests.test_d"]


@pytest.mark.slow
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
