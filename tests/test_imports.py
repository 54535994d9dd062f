"""The package's modules import one way: no module of dvlprob/ imports another that imports it
back, directly or through others (every import statement counts, TYPE_CHECKING ones too)."""

import ast
from pathlib import Path

from tests.conftest import ROOT

PACKAGE = ROOT / "dvlprob"


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path, modules: set[str]) -> set[str]:
    """The dvlprob modules a file imports: ``import a.b``, ``from a.b import c`` (a.b, or a.b.c
    when c is a module), relative imports resolved."""
    out, package = set(), module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            out |= {f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names}
    return {m for m in out if m in modules}


def graph() -> dict[str, set[str]]:
    files = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {m: imports(p, set(files)) - {m} for m, p in files.items()}


def cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """A cycle of the directed graph as a path that returns to its start, or None (DFS)."""
    state, stack = {}, []

    def visit(m: str) -> list[str] | None:
        state[m] = "open"
        stack.append(m)
        for n in sorted(edges.get(m, ())):
            if state.get(n) == "open":
                return stack[stack.index(n):] + [n]
            if n not in state and (found := visit(n)):
                return found
        state[m] = "done"
        stack.pop()
        return None

    for m in sorted(edges):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_no_module_imports_one_that_imports_it_back():
    edges = graph()
    assert len(edges) > 30 and "dvlprob.nav.states" in edges["dvlprob.nav.ekf"]
    assert cycle(edges) is None, " -> ".join(cycle(edges))


def test_the_walk_finds_a_cycle():
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert cycle({"a": {"b"}, "b": set()}) is None


#: Layers that are library code: usable without the app, so they import neither Hydra nor MLflow
#: (nor anything of dvlprob that does).
LIBRARY = ("dvlprob.nav", "dvlprob.data", "dvlprob.dvl", "dvlprob.estimators")
APP_ONLY = ("hydra", "mlflow")
#: The longest module (lines) that stays readable in one sitting.
MAX_MODULE_LINES = 400


def external_imports(path: Path) -> set[str]:
    """The top-level packages a file imports, outside dvlprob."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.add(node.module.split(".")[0])
    return out - {"dvlprob"}


def test_the_library_layers_import_no_hydra_and_no_mlflow():
    files = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    edges = graph()
    seen, todo = set(), [m for m in files if m.startswith(LIBRARY)]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += edges[m]
    offenders = {m: sorted(external_imports(files[m]) & set(APP_ONLY)) for m in sorted(seen)}
    assert "dvlprob.config.registry" not in seen and "dvlprob.nav.ekf" in seen
    assert not {m: bad for m, bad in offenders.items() if bad}
    assert external_imports(files["dvlprob.config.registry"]) & {"hydra"}  # the walk sees what it looks for


def test_no_module_is_longer_than_a_sitting():
    lengths = {module_name(p): len(p.read_text().splitlines()) for p in PACKAGE.rglob("*.py")}
    assert max(lengths.values()) > 250 and not {m: n for m, n in lengths.items() if n > MAX_MODULE_LINES}


#: The layers, lowest first: a module may import from its own layer and those below, never from one
#: above (docs/architecture.md). Each module is in the layer of the longest prefix listed.
LAYERS = (
    ("dvlprob.core", "dvlprob.units", "dvlprob.rotations", "dvlprob.earth", "dvlprob.files", "dvlprob.memo",
     "dvlprob.timings", "dvlprob.random_streams"),
    ("dvlprob.dvl", "dvlprob.dvl_report"),
    ("dvlprob.data",),
    ("dvlprob.metrics",),
    ("dvlprob.nav",),
    ("dvlprob.config",),
    ("dvlprob.datasets",),
    ("dvlprob.calibration",),
    ("dvlprob.estimators",),
    ("dvlprob.beams", "dvlprob.labels"),
    ("dvlprob.run", "dvlprob.build", "dvlprob.commands", "dvlprob.figures", "dvlprob.tracking", "dvlprob.report", "dvlprob.sweep"),
    ("dvlprob.app", "dvlprob.__main__", "dvlprob.config_reference", "dvlprob"),
)


def layer(module: str) -> int:
    """The layer of ``module``: that of the longest prefix in ``LAYERS`` it starts with."""
    best = max((p for ps in LAYERS for p in ps if module == p or module.startswith(p + ".")), key=len)
    return next(i for i, ps in enumerate(LAYERS) if best in ps)


def test_no_module_imports_one_from_a_layer_above_it():
    edges = graph()
    upward = sorted(f"{m} ({layer(m)}) -> {d} ({layer(d)})" for m, ds in edges.items() for d in ds if layer(d) > layer(m))
    assert not upward, "\n".join(upward)
    assert layer("dvlprob.nav.navigator") < layer("dvlprob.config") and layer("dvlprob.data.sim") < layer("dvlprob.config")


def test_the_layer_test_sees_an_upward_import():
    assert layer("dvlprob.nav.ekf") > layer("dvlprob.data.trajectory") and layer("dvlprob.run.job") > layer("dvlprob.nav")
    assert layer("dvlprob.calibration.installation") == layer("dvlprob.calibration")


#: The job's edge: where a composed ``Config`` is taken and turned into objects (docs/architecture.md).
EDGE = {"dvlprob.build": None, "dvlprob.commands": None, "dvlprob.app": None, "dvlprob.sweep": None,
        "dvlprob.run.job": {"run", "preflight"}}


def root_config_takers(path: Path) -> set[str]:
    """The functions of a file with a parameter annotated as the root ``Config``."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            args = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
            names = {ast.unparse(a.annotation).strip("'\"") for a in args if a.annotation is not None}
            if names & {"Config", "config.Config"}:
                out.add(node.name)
    return out


def test_no_function_below_the_build_step_takes_the_root_config():
    takers = {module_name(p): root_config_takers(p) for p in PACKAGE.rglob("*.py")
              if not module_name(p).startswith("dvlprob.config")}
    assert takers["dvlprob.build"] >= {"job_parts", "scoring"}  # the scan sees them
    below = {m: fs - (EDGE[m] or fs) if m in EDGE else fs for m, fs in takers.items()}
    assert not {m: fs for m, fs in below.items() if fs}
