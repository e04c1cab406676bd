"""Kernels know nothing of MPI or files; mpi4py only in the MPI layer (docs/architecture.md#layers)."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "parsph"


def imported_modules(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            yield node.module.split(".")[0]


def test_kernels_import_only_numpy_numba_math():
    files = list((PKG / "kernels").glob("*.py"))
    assert files
    for f in files:
        bad = set(imported_modules(f)) - {"numpy", "numba", "math"}
        assert not bad, f"{f.name} imports {bad}"


def test_mpi4py_only_in_parallel_layer_io_and_entry_points():
    allowed = {"parallel", "io"}
    for f in PKG.rglob("*.py"):
        rel = f.relative_to(PKG)
        if rel.parts[0] in allowed or rel.name in ("__main__.py", "simulation.py"):
            continue
        assert "mpi4py" not in set(imported_modules(f)), f"{rel} imports mpi4py"
