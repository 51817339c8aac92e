"""The package's layout: no import cycle, no library module importing an entry point, and the
library API and the BOP reader usable without OpenGL."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import tripose

PACKAGE = Path(tripose.__file__).parent
#: The commands users type (``python -m tripose.<name>``): thin, and imported by nothing.
ENTRY_POINTS = {"tripose.train", "tripose.evaluate", "tripose.predict", "tripose.preview", "tripose.report",
                "tripose.diagnose", "tripose.export"}
#: What the package's top level holds besides the entry points.
TOP_LEVEL = {"tripose", "tripose.predictor"}


def _modules() -> dict[str, Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        parts = p.relative_to(PACKAGE.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def _imports(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Each module's imports of other tripose modules (anywhere in its body, lazy ones too)."""
    graph = {}
    for name, path in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and node.module.startswith("tripose"):
                found.add(node.module)
                found.update(f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in modules)
            elif isinstance(node, ast.Import):
                found.update(a.name for a in node.names if a.name.startswith("tripose"))
        graph[name] = {m for m in found if m in modules and m != name and m != "tripose"}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle, as a path, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(v: str) -> list[str] | None:
        state[v] = 1
        stack.append(v)
        for w in sorted(graph[v]):
            if state.get(w) == 1:
                return stack[stack.index(w):] + [w]
            if w not in state and (found := visit(w)):
                return found
        stack.pop()
        state[v] = 2
        return None

    for v in sorted(graph):
        if v not in state and (found := visit(v)):
            return found
    return None


def test_the_layout_reader_finds_a_planted_cycle():
    # The checks below would pass on a reader that sees nothing: show that it sees cycles.
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None
    graph = _imports(_modules())
    assert "tripose.run.builders" in graph["tripose.train"]  # it reads real imports


def test_no_import_cycle_and_no_library_module_imports_an_entry_point():
    modules = _modules()
    graph = _imports(modules)
    assert _cycle(graph) is None, f"import cycle: {' -> '.join(_cycle(graph))}"
    bad = sorted(f"{m} imports {e}" for m, deps in graph.items() for e in deps & ENTRY_POINTS)
    assert not bad, bad
    loose = sorted(m for m in modules if m.count(".") == 1 and m not in ENTRY_POINTS | TOP_LEVEL
                   and not (PACKAGE / m.split(".")[1]).is_dir())
    assert not loose, f"loose modules at the package's top level: {loose}"


def test_predictor_and_bop_reader_load_no_opengl():
    code = ("import sys\nfrom tripose import Predictor\nimport tripose.data.bop, tripose.data.detections, "
            "tripose.metrics.bop_errors\nprint(sorted(m for m in ('pyrender', 'OpenGL') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


def test_the_pure_core_imports_no_lightning_hydra_or_opengl():
    core = ("geometry", "models", "losses", "retrieval", "metrics", "augment")
    bad = []
    for pkg in core:
        for path in (PACKAGE / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                    [node.module or ""] if isinstance(node, ast.ImportFrom) else []
                bad += [f"{path.relative_to(PACKAGE)}: {n}" for n in names
                        if n.split(".")[0] in ("lightning", "hydra", "omegaconf", "pyrender", "OpenGL")]
    assert not bad, bad
