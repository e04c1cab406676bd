"""tools/bitwise_harness.py on one case: record, a rerun is bitwise equal, a 1-ulp change is found."""
import importlib
import json
import sys
from pathlib import Path

import numpy as np

TOOLS = Path(__file__).resolve().parent.parent / "tools"


def harness():
    if str(TOOLS) not in sys.path:
        sys.path.insert(0, str(TOOLS))
    return importlib.import_module("bitwise_harness")


def test_record_compare_and_a_changed_bit(tmp_path, capsys):
    bh = harness()
    ref = tmp_path / "ref"
    assert bh.main(["record", str(ref), "--case", "paper"]) == 0
    manifest = json.loads((ref / "manifest.json").read_text())
    case = manifest["cases"]["paper"]
    assert case["steps"] == bh.CASES["paper"]["steps"] and case["n_particles"] == 576 and case["n_builds"] > 3
    assert manifest["git_commit"] and manifest["parsph_version"] and case["wall_seconds"] > 0
    with np.load(ref / "paper.npz") as z:
        assert np.array_equal(z["state.gid"], np.arange(576))
        assert {"state.x", "state.v", "state.Q", "state.rho", "state.acc", "state.drhodt", "ts.polymer_stress",
                "ts.step"} <= set(z.files) and "ts.wall_seconds" not in z.files
        arrays = dict(z)
    capsys.readouterr()

    assert bh.main(["compare", str(ref), "--case", "paper"]) == 0  # the run is reproducible
    assert "all bitwise equal: 1 case(s)" in capsys.readouterr().out

    arrays["state.x"][17, 0] = np.nextafter(arrays["state.x"][17, 0], 2.0)  # one ulp of one coordinate
    arrays["ts.Q2_mean"][5] *= 1 + 1e-14
    np.savez(ref / "paper.npz", **arrays)
    assert bh.main(["compare", str(ref), "--case", "paper"]) == 1
    out = capsys.readouterr().out
    assert "NO" in out and "x 1.11e-16" in out and "Q2_mean (step 50, rel " in out and "DIFFERENCES FOUND" in out
    assert bh.main(["compare", str(ref), "--case", "paper", "--tolerance", "1e-12"]) == 0
    out = capsys.readouterr().out
    assert "no (within 1e-12)" in out and "needed --tolerance 1e-12 (not bitwise equal): paper" in out


def test_array_comparison():
    bh = harness()
    a = np.array([[1.0, 2.0], [0.0, np.nan]])
    assert bh._compare_arrays(a, a.copy()) == (True, 0.0, True, None)
    b = a.copy()
    b[1, 0] = -0.0  # equal values, different bits
    assert bh._compare_arrays(a, b)[0] is False and bh._compare_arrays(a, b)[1] == 0.0
    b = a.copy()
    b[1, 0] = 1e-3
    eq, rel, ok, first = bh._compare_arrays(a, b, tol=1e-2)
    assert (eq, rel, ok, first) == (False, 0.5e-3, True, 1)
    b[1, 1] = 0.0  # a NaN that went away
    assert bh._compare_arrays(a, b, tol=1.0)[1:3] == (float("inf"), False)
    assert bh._compare_arrays(np.arange(3), np.arange(4))[0] is False


def test_slp_vectoriser_changes_no_bit(tmp_path, capsys, monkeypatch):
    """parsph turns on LLVM's SLP vectoriser (parsph/__init__.py), which numba leaves off by default
    after miscompilations: every kernel these cases run, compiled afresh with it and without it, gives
    bitwise the same end state and time series (2D packed passes of both discretisations, summation
    density, Laplacian, samples with their noise, the full model's loops, 3D)."""
    bh = harness()
    cases = "paper,smooth_samples_gdot1,full,paper_3d"
    monkeypatch.setenv("NUMBA_SLP_VECTORIZE", "0")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache_without"))  # compiled here, not loaded
    assert bh.main(["record", str(tmp_path / "ref"), "--case", cases]) == 0
    monkeypatch.setenv("NUMBA_SLP_VECTORIZE", "1")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache_with"))
    capsys.readouterr()
    assert bh.main(["compare", str(tmp_path / "ref"), "--case", cases]) == 0
    assert "all bitwise equal: 4 case(s)" in capsys.readouterr().out
    assert any((tmp_path / "cache_without").rglob("*.nbi")) and any((tmp_path / "cache_with").rglob("*.nbi"))
