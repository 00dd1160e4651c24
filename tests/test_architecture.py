"""The architecture's import rules, checked on the source tree.

A field deployment carries ``offboard`` alone, so it must never import
``vehicle_mock`` (which holds the simulated side: the plant, the autopilot
personalities and the in-process study); the mock itself never depends on the
study; the pure cores must not reach for I/O.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("offboard", "vehicle_mock")
STUDY = "vehicle_mock/study"
IO_MODULES = {"asyncio", "socket", "serial", "aiomqtt", "paho", "pymavlink", "mavsdk", "subprocess"}
PURE_CORES = ("offboard/control", "offboard/estimation", "offboard/missions", "vehicle_mock/plant")
# the flight's decisions and its control tick, kept apart from the asyncio glue around them
PURE_APP_MODULES = (
    "offboard/app/supervisor.py",
    "offboard/app/vehicle_faults.py",
    "offboard/app/step.py",
    "offboard/app/plan.py",
    "offboard/app/tick.py",
    "offboard/app/pilot_gate.py",
    "offboard/state.py",
    "offboard/wire.py",
)
# what a pure module must not load, directly or through anything it imports
# (not socket: pydantic's plugin loader reaches it through importlib.metadata -> email;
# no project code opens one, and the direct-import check above holds the pure cores to that)
LOADED_IO_MODULES = ("asyncio", "pymavlink", "aiomqtt", "serial", "paho")
PURE_IMPORTS = (
    "offboard.state",
    "offboard.wire",
    "offboard.app.tick",
    "offboard.app.supervisor",
    "offboard.app.vehicle_faults",
    "offboard.app.step",
    "offboard.app.plan",
    "offboard.control",
    "offboard.estimation",
    "offboard.missions",
    "vehicle_mock.plant",
)


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import: resolve against the file's package
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                names.add(".".join([*base, node.module] if node.module else base))
            elif node.module:
                names.add(node.module)
    return names


def python_files(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def test_packages_exist():
    for package in PACKAGES:
        assert (ROOT / package / "__init__.py").is_file(), package


@pytest.mark.parametrize("path", python_files("offboard"), ids=lambda p: str(p.relative_to(ROOT)))
def test_offboard_never_imports_the_simulated_side(path):
    for name in imported_modules(path):
        top = name.split(".")[0]
        assert top not in {"vehicle_mock", "study"}, f"{path.relative_to(ROOT)} imports {name}"


def test_there_is_no_top_level_study_package():
    assert not (ROOT / "study").exists()
    assert (ROOT / STUDY / "__init__.py").is_file()


@pytest.mark.parametrize(
    "path",
    [p for p in python_files("vehicle_mock") if not p.is_relative_to(ROOT / STUDY)],
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_mock_never_imports_the_study(path):
    for name in imported_modules(path):
        assert not name.startswith("vehicle_mock.study"), f"{path.relative_to(ROOT)} imports {name}"


@pytest.mark.parametrize(
    "path",
    [p for core in PURE_CORES for p in python_files(core)],
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_pure_cores_do_no_io(path):
    for name in imported_modules(path):
        assert name.split(".")[0] not in IO_MODULES, f"{path.relative_to(ROOT)} imports {name}"


@pytest.mark.parametrize("relative", PURE_APP_MODULES)
def test_flight_decisions_and_the_control_tick_do_no_io(relative):
    path = ROOT / relative
    for name in imported_modules(path):
        top = name.split(".")[0]
        assert top not in IO_MODULES | {"time"}, f"{relative} imports {name}"


@pytest.mark.parametrize("module", PURE_IMPORTS)
def test_pure_modules_load_no_io_in_a_fresh_interpreter(module):
    # the source check sees one file's imports; this sees everything they pull in
    probe = (
        f"import sys, {module}; "
        f"print(' '.join(m for m in {LOADED_IO_MODULES!r} if m in sys.modules))"
    )
    result = subprocess.run(
        [sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=True
    )
    loaded = result.stdout.split()
    assert not loaded, f"importing {module} loads {', '.join(loaded)}"


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_import_graph() -> dict[str, set[str]]:
    files = [p for package in PACKAGES for p in python_files(package)]
    modules = {module_name(p): p for p in files}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets = set()
        for imported in imported_modules(path):
            # "from pkg import mod" names a module or an attribute: take the longest known prefix
            parts = imported.split(".")
            for cut in range(len(parts), 0, -1):
                candidate = ".".join(parts[:cut])
                if candidate in modules and candidate != name:
                    targets.add(candidate)
                    break
        graph[name] = targets
    return graph


def test_no_import_cycles_between_subpackages():
    """Sub-packages (offboard.control, offboard.app, vehicle_mock.plant, ...) form a DAG."""

    def subpackage(module: str) -> str:
        return ".".join(module.split(".")[:2])

    edges: dict[str, set[str]] = {}
    for source, targets in project_import_graph().items():
        for target in targets:
            a, b = subpackage(source), subpackage(target)
            if a != b and not b.endswith(("__init__",)) and b not in PACKAGES:
                edges.setdefault(a, set()).add(b)
    visiting, done = set(), set()

    def visit(node: str, trail: list[str]) -> None:
        assert node not in visiting, "import cycle: " + " -> ".join([*trail, node])
        if node in done:
            return
        visiting.add(node)
        for nxt in sorted(edges.get(node, ())):
            visit(nxt, [*trail, node])
        visiting.discard(node)
        done.add(node)

    for node in sorted(edges):
        visit(node, [])


class _ModuleLevelImports(ast.NodeVisitor):
    """The modules a file imports while it is being imported: its top level, class bodies
    and ``if TYPE_CHECKING:`` blocks (a circle there is still one for the type checker),
    not function bodies, which import only when called."""

    def __init__(self, package: str, modules: set[str]) -> None:
        self.package = package
        self.modules = modules
        self.found: set[str] = set()

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        pass

    def visit_AsyncFunctionDef(self, node: ast.AsyncFunctionDef) -> None:
        pass

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            parts = self.package.split(".")
            base = ".".join(parts[: len(parts) - node.level + 1])
            source = f"{base}.{node.module}" if node.module else base
        else:
            source = node.module or ""
        for alias in node.names:
            # "from pkg import name": a submodule if there is one, else an attribute of pkg
            submodule = f"{source}.{alias.name}"
            self._add(submodule if submodule in self.modules else source)

    def _add(self, name: str) -> None:
        parts = name.split(".")
        for cut in range(len(parts), 0, -1):
            candidate = ".".join(parts[:cut])
            if candidate in self.modules:
                self.found.add(candidate)
                return


def module_level_import_graph() -> dict[str, set[str]]:
    paths = {module_name(p): p for package in PACKAGES for p in python_files(package)}
    graph: dict[str, set[str]] = {}
    for name, path in paths.items():
        package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
        visitor = _ModuleLevelImports(package, set(paths))
        visitor.visit(ast.parse(path.read_text(), filename=str(path)))
        graph[name] = visitor.found - {name}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (first module repeated at the end) per edge that closes one, in a
    depth-first walk; empty when the graph is a DAG."""
    cycles: list[list[str]] = []
    on_trail: dict[str, int] = {}
    done: set[str] = set()
    trail: list[str] = []

    def visit(node: str) -> None:
        on_trail[node] = len(trail)
        trail.append(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt in on_trail:
                cycles.append([*trail[on_trail[nxt] :], nxt])
            elif nxt not in done:
                visit(nxt)
        trail.pop()
        del on_trail[node]
        done.add(node)

    for node in sorted(graph):
        if node not in done:
            visit(node)
    return cycles


def test_import_cycles_are_found():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set()}
    assert import_cycles(graph) == [["a", "b", "c", "a"]]
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_no_import_cycles_between_modules():
    """No module of either package imports, at module level, a module that imports it back."""
    cycles = import_cycles(module_level_import_graph())
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)
