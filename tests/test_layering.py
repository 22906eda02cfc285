"""Contract: pure modules do no I/O; firmware and plant share nothing but model/, bus/ and dbc/."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
IO_LIBRARIES = {"can", "cantools", "rerun", "socket", "subprocess", "tqdm", "time"}
PURE_PACKAGES = ("model", "plant", "firmware", "scenario")
#: a process's entry, its node, loop and watchdogs read the clock; native.py runs the C compiler,
#: cortex_m4.py the cross compiler and the emulated Cortex-M4
EDGE_MODULES = {"main.py", "node.py", "loop.py", "loop_clock.py", "node_supervision.py", "native.py", "cortex_m4.py"}


PACKAGE = "exohil"
SUBPACKAGES = ("bus", "dbc", "design", "firmware", "model", "plant", "record", "scenario", "tools")


def raw_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add("." * node.level + node.module)
    return names


def imports(path: Path) -> set[str]:
    """What a module imports, the project's own modules without the ``exohil.`` prefix (so
    ``exohil.plant.drive`` reads ``plant.drive``)."""
    return {n[len(PACKAGE) + 1:] if n.startswith(PACKAGE + ".") else n for n in raw_imports(path)}


def test_the_project_is_imported_as_one_package():
    """Every import of the project's own code goes through ``exohil.``: a bare ``import bus``
    would load a second copy of the module from the working directory."""
    for package in SUBPACKAGES:
        for path in modules(package):
            bare = {n for n in raw_imports(path) if n.split(".")[0] in SUBPACKAGES or n.startswith(".")}
            assert not bare, f"{path.relative_to(ROOT)} imports {bare}; expected exohil.<package>"
    for path in sorted((ROOT / "tests").glob("*.py")):
        bare = {n for n in raw_imports(path) if n.split(".")[0] in SUBPACKAGES}
        assert not bare, f"{path.relative_to(ROOT)} imports {bare}; expected exohil.<package>"


def modules(package):
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", PURE_PACKAGES)
def test_pure_modules_import_no_io_library(package):
    for path in modules(package):
        if path.name in EDGE_MODULES:
            continue
        bad = {n for n in imports(path) if n.split(".")[0] in IO_LIBRARIES}
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


@pytest.mark.parametrize("package, forbidden", [("firmware", "plant"), ("plant", "firmware"),
                                                ("model", "plant"), ("model", "firmware"),
                                                ("model", "tools"), ("firmware", "tools"), ("plant", "tools"),
                                                ("scenario", "tools"), ("bus", "tools"), ("model", "scenario")])
def test_packages_do_not_import_each_other(package, forbidden):
    for path in modules(package):
        bad = {n for n in imports(path) if n.split(".")[0] == forbidden}
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_only_bus_talks_to_python_can_and_cantools():
    allowed = {ROOT / "tools" / "gen" / "dbc.py"}      # generates the DBC with cantools' objects
    for package in ("model", "plant", "firmware", "design", "dbc", "tools"):
        for path in modules(package):
            if path in allowed:
                continue
            bad = {n for n in imports(path) if n.split(".")[0] in ("can", "cantools", "can_remote")}
            assert not bad, f"{path.relative_to(ROOT)} imports {bad}; go through bus/"


def test_only_record_talks_to_rerun():
    for package in ("model", "plant", "firmware", "design", "dbc", "bus", "tools"):
        for path in modules(package):
            bad = {n for n in imports(path) if n.split(".")[0] == "rerun"}
            assert not bad, f"{path.relative_to(ROOT)} imports {bad}; go through record/"


#: the rooms of tools/ and what each may import of the others: the command line on top (it
#: parses, builds a run's options, calls the rig or a study, prints); studies and benchmarks
#: use the rig; the generators stand alone but for the in-process loop; the rig uses none of them
ROOMS = {"cli": {"rig", "studies", "bench", "gen"}, "studies": {"rig"}, "bench": {"rig", "studies"},
         "gen": {"rig"}, "rig": set()}


def test_tools_has_its_rooms_and_nothing_loose():
    loose = [p.name for p in (ROOT / "tools").glob("*.py") if p.name != "__init__.py"]
    assert loose == [] and {p.name for p in (ROOT / "tools").iterdir() if (p / "__init__.py").exists()} == set(ROOMS)


@pytest.mark.parametrize("room", sorted(ROOMS))
def test_each_room_of_tools_imports_only_the_rooms_below_it(room):
    for path in modules(f"tools/{room}"):
        used = {n.split(".")[1] for n in imports(path) if n.startswith("tools.") and n.count(".") >= 1}
        bad = used - ROOMS[room] - {room}
        assert not bad, f"{path.relative_to(ROOT)} imports tools.{bad}; tools/{room} may import {sorted(ROOMS[room])}"



#: the most parameters a function of the rig takes (self aside): more travel in an options object
MAX_PARAMETERS = 8


def test_no_function_of_the_rig_takes_more_than_a_handful_of_parameters():
    too_many = []
    for path in modules("tools/rig"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                a = node.args
                count = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) - (a.args[:1] != [] and a.args[0].arg in ("self", "cls"))
                if count > MAX_PARAMETERS:
                    too_many.append(f"{path.relative_to(ROOT)}: {node.name} takes {count}")
    assert not too_many, "; ".join(too_many)
