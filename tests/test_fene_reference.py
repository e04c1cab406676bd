"""Tests of tools/fene_bd.py, the independent Brownian-dynamics (BD) reference for FENE
dumbbells in prescribed homogeneous steady shear (docs/validation.md#fene-springs; below, V1 labels
the equilibrium <Q^2>, V8 the zero-shear limits, V2 the Hookean steady shear of
docs/physics.md#hookean-reference-results), and of
its stored output tests/data/fene_bd_reference.json (b = 50; D = 2, 3; Wi = 0, 0.1, 1, 10).

The script is imported by path (importlib), so these tests run the same code that made the
stored file. Every statistical tolerance is 3 standard errors of the estimate under test,
the SE estimated by the script from the scatter over independent dumbbells (per-dumbbell
time averages, after the control-variate correction and the dt -> 0 extrapolation), with
fixed seeds: each test is deterministic. Where the reference differs from an exact result
by a known amount (the O(Wi^2) shear thinning at Wi = 0.1), that amount is added to the
bound; the extra 2 % of the quick-mode checks is the allowance the brief asks for, not a
fudge for a known bias (the biases there are < 0.5 % and listed in the test docstrings).
Run time: a few seconds (the quick BD runs use 3000 dumbbells).
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest
from util import load_script

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data" / "fene_bd_reference.json"
B = 50.0
K_SE = 3.0


@pytest.fixture(scope="module")
def bd():
    return load_script("fene_bd")


@pytest.fixture(scope="module")
def quick(bd, tmp_path_factory):
    """The script's --quick mode through its command line (main), D = 2 and 3, Wi = 0, 0.1."""
    out = tmp_path_factory.mktemp("fene_bd") / "quick.json"
    assert bd.main(["--quick", "--dim", "2,3", "--wi", "0,0.1", "--seed", "12345",
                    "--out", str(out)]) == 0
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def reference():
    return json.loads(DATA.read_text())


def case_of(data, dim, wi):
    found = [c for c in data["cases"] if c["dim"] == dim and c["wi"] == wi]
    assert len(found) == 1, (dim, wi)
    return found[0]


def within(value, exact, se, rel=0.0, extra=0.0):
    """|value - exact| <= 3 SE + rel |exact| + extra, with a readable message."""
    bound = K_SE * se + rel * abs(exact) + extra
    return abs(value - exact) <= bound, f"{value:.6g} vs {exact:.6g}: |diff| {abs(value - exact):.3g} > bound {bound:.3g} (SE {se:.3g})"


# ----------------------------------------------------------------------------- (a) quick mode
@pytest.mark.parametrize("dim", [2, 3])
def test_quick_equilibrium(quick, dim):
    """Wi = 0: <Q^2> = D b/(b+D+2) (V1) and the FDT check <f Qx^2> = <f Qy^2> = 1, each within
    3 SE (its own SE, seed 12345, 3000 dumbbells) + 2 %. Known biases: none (exact
    equilibrium start; dt bias ~1e-5, removed by the extrapolation)."""
    c = case_of(quick, dim, 0.0)
    ok, msg = within(c["Q2"], dim * B / (B + dim + 2), c["Q2_se"], rel=0.02)
    assert ok, msg
    for name in ("fxx", "fyy"):
        d = c["details"][name]["dt2"]
        ok, msg = within(d["value"], 1.0, d["se"], rel=0.02)
        assert ok, f"<f Q Q>_{name}: {msg}"


@pytest.mark.parametrize("dim", [2, 3])
def test_quick_zero_shear_limits(quick, dim):
    """Wi = 0.1: eta_p/C3 -> b/(b+D+2), Psi_1/C3 -> 2 b^2/((b+D+2)(b+D+4)) (V8), each within
    3 SE (own SE, seed 12345) + 2 %. Known shifts, all inside the 2 %: O(Wi^2) shear
    thinning of eta_p, 0.06 % (wi2_coefficient); start-up transient left after
    t_discard = 6, < 0.1 % (eta_p) and < 0.5 % (Psi_1). SE here: ~0.8 % (eta_p), ~8 % (Psi_1)."""
    c = case_of(quick, dim, 0.1)
    zs = c["exact"]
    ok, msg = within(c["eta_p"], zs["eta_p0"], c["eta_p_se"], rel=0.02)
    assert ok, "eta_p " + msg
    ok, msg = within(c["Psi_1"], zs["psi1_0"], c["Psi_1_se"], rel=0.02)
    assert ok, "Psi_1 " + msg
    assert c["Q2_se"] > 0 and c["eta_p_se"] > 0


# ----------------------------------------------------------------------------- (b) stored, Wi = 0.1
@pytest.mark.parametrize("dim", [2, 3])
def test_reference_low_wi_eta_matches_zero_shear_limit(bd, reference, dim):
    """Stored Wi = 0.1: |eta_p/C3 - b/(b+D+2)| <= |c2| Wi^2 + 3 SE, with c2 the exact O(Wi^2)
    coefficient of eta_p(Wi) = eta_p0 + c2 Wi^2 + O(Wi^4) (second-order Fokker-Planck
    solution, bd.wi2_coefficient): b = 50, Wi = 0.1 gives |c2| Wi^2 = 5.3e-4 (2D) and
    5.0e-4 (3D), i.e. bounds of ~5e-4 + 3 SE (SE ~ 5e-4). The O(Wi^4) remainder is
    ~1e-6 (from the Wi = 1 data: eta_p(1) - eta_p0 - c2 ~ 0.01). The same holds for the
    Giesekus estimator <Qy^2>, whose SE (~1e-4) resolves the shift: checked against
    eta_p0 + c2 Wi^2 within 3 SE + 1e-5."""
    c = case_of(reference, dim, 0.1)
    wi = 0.1
    eta0 = B / (B + dim + 2)
    c2 = bd.wi2_coefficient(dim, B)
    assert c["exact"]["wi2_coefficient"] == pytest.approx(c2, rel=1e-12)
    ok, msg = within(c["eta_p"], eta0, c["eta_p_se"], extra=abs(c2) * wi ** 2)
    assert ok, msg
    g = c["details"]["eta_p_giesekus"]["dt2"]
    ok, msg = within(g["value"], eta0 + c2 * wi ** 2, g["se"], extra=1e-5)
    assert ok, "Giesekus " + msg


@pytest.mark.parametrize("dim", [2, 3])
def test_reference_equilibrium_and_low_wi_psi1(reference, dim):
    """Stored Wi = 0: <Q^2> = D b/(b+D+2) within 3 SE (exact; no allowance). Stored Wi = 0.1:
    Psi_1/C3 against the zero-shear limit within 3 SE + 1 % (its O(Wi^2) shift is not
    known in closed form; for eta_p it is 0.06 %)."""
    c0 = case_of(reference, dim, 0.0)
    ok, msg = within(c0["Q2"], dim * B / (B + dim + 2), c0["Q2_se"])
    assert ok, msg
    c = case_of(reference, dim, 0.1)
    ok, msg = within(c["Psi_1"], c["exact"]["psi1_0"], c["Psi_1_se"], rel=0.01)
    assert ok, msg


# ----------------------------------------------------------------------------- (c) Hookean mode
@pytest.mark.parametrize("dim,wi", [(2, 1.0), (3, 0.5)])
def test_hookean_mode_exact_moments(bd, dim, wi):
    """The same integrator with f = 1 (seed 7, 3000 dumbbells, dt -> 0 extrapolated, no
    control variate): <Qx Qy> = Wi, <Qx^2> = 1 + 2 Wi^2, <Qy^2> = 1, <Q^2> = D + 2 Wi^2
    (V2), each within 3 SE plus the exactly computed bias of what is simulated (start-up
    transient after t_discard and the finest-dt discretisation, from the covariance
    recursion; < 0.2 SE here)."""
    c = bd.run_case(dim, B, wi, 3000, 10.0, 6.0, seed=7, spring="hookean")
    exact = {"fxx": 1 + 2 * wi ** 2, "fyy": 1.0, "Q2": dim + 2 * wi ** 2, "eta_p": 1.0}
    expected = c["exact_finest_dt_average"]
    known = {"fxx": expected["Axx"], "fyy": expected["Ayy"], "Q2": expected["Q2"],
             "eta_p": expected["eta_p"]}
    for name, value in exact.items():
        d = c["details"][name]["dt2"]
        bias = abs(known[name] - value)
        assert bias < 0.2 * d["se"], (name, bias, d["se"])
        ok, msg = within(d["value"], value, d["se"], extra=bias)
        assert ok, f"{name}: {msg}"


def test_hookean_scheme_is_weakly_second_order(bd):
    """Deterministic (no SE): the stationary <QQ> of the discrete Hookean chain (discrete
    Lyapunov equation) differs from the exact one by c dt^2, which is why the script
    extrapolates with a + c dt^2: the bias ratio between dt and dt/2 is 4 to 1e-3, and the
    <Qx Qy> bias is Wi dt^2/16 (2e-5 relative at dt = 0.01)."""
    for dim, wi in ((2, 1.0), (3, 10.0)):
        exact = bd.hookean_exact(dim, wi)
        e1 = bd.hookean_discrete_stationary(dim, wi, 0.01) - exact
        e2 = bd.hookean_discrete_stationary(dim, wi, 0.005) - exact
        assert e1[0, 1] / e2[0, 1] == pytest.approx(4.0, rel=1e-3)
        assert abs(e1[0, 1]) == pytest.approx(wi * 0.01 ** 2 / 16, rel=1e-3)
        assert abs(e1[1, 1]) < 1e-10 and abs(e1[0, 0]) < 1e-6 * (1 + 2 * wi ** 2)


# ----------------------------------------------------------------------------- (d) stored file
def test_reference_file_contents(reference):
    """Keys, the case grid (D = 2, 3 x Wi = 0, 0.1, 1, 10, b = 50), >= 1e5 dumbbells, three
    time steps, provenance (command, date, seed); SE of eta_p < 1 % at Wi = 1 and 10 (the
    reference's own SE estimate), and < 0.5 % on eta_p and <Q^2> everywhere (the target)."""
    for key in ("command", "date", "seed", "units", "cases", "total_cpu_seconds"):
        assert key in reference
    assert "fene_bd.py" in reference["command"]
    grid = sorted((c["dim"], c["wi"]) for c in reference["cases"])
    assert grid == sorted((d, w) for d in (2, 3) for w in (0.0, 0.1, 1.0, 10.0))
    for c in reference["cases"]:
        assert c["b"] == B and c["spring"] == "fene"
        assert c["n_dumbbells"] >= 100_000 and len(c["dts"]) == 3
        for key in ("t_end", "t_discard", "seed", "Q2", "Q2_se", "details", "exact", "fenep"):
            assert key in c
        assert 0 < c["Q2_se"] < 0.005 * c["Q2"]
        if c["wi"] == 0:
            assert "eta_p" not in c
            continue
        for key in ("eta_p", "eta_p_se", "Psi_1", "Psi_1_se"):
            assert key in c and math.isfinite(c[key])
        assert 0 < c["eta_p_se"] < 0.005 * c["eta_p"]
        if c["wi"] >= 1:
            assert c["eta_p_se"] < 0.01 * c["eta_p"]


@pytest.mark.parametrize("dim", [2, 3])
def test_reference_kramers_equals_giesekus(reference, dim):
    """The Kramers (<f QQ>) and Giesekus (<QQ>) forms of eta_p and Psi_1 agree at every
    Wi > 0 within 3 sqrt(SE_K^2 + SE_G^2) (conservative: both come from the same dumbbells
    and are positively correlated): a check of the drift/noise balance of the integrator
    and of the dt -> 0 extrapolation."""
    for c in reference["cases"]:
        if c["dim"] != dim or c["wi"] == 0:
            continue
        for name in ("eta_p", "Psi_1"):
            k = c["details"][name]["dt2"]
            g = c["details"][name + "_giesekus"]["dt2"]
            se = math.hypot(k["se"], g["se"])
            assert abs(k["value"] - g["value"]) <= K_SE * se, (c["wi"], name, k, g)


# ----------------------------------------------------------------------------- helpers of the script
def test_corrector_root_against_bisection(bd):
    """The vectorised cubic solve: |Q'| from the corrector agrees with bisection to 1e-12 and
    stays in [0, sqrt b), for |R| from 0 to 3 sqrt(b) and dt from 1e-4 to 0.3."""
    for b in (5.0, 50.0):
        r = np.concatenate([[0.0], np.logspace(-10, 0, 50), np.linspace(0, 3 * math.sqrt(b), 4001)])
        for dt in (1e-4, 0.01, 0.3):
            q = bd.corrector_length(r, b, dt)
            lo, hi = np.zeros_like(r), np.full_like(r, math.sqrt(b))
            for _ in range(80):
                mid = 0.5 * (lo + hi)
                left = mid * (1 + dt / 4 / (1 - mid * mid / b)) < r
                lo, hi = np.where(left, mid, lo), np.where(left, hi, mid)
            assert np.max(np.abs(q - 0.5 * (lo + hi))) < 1e-12
            assert q.min() >= 0 and q.max() < math.sqrt(b)


def test_wi2_coefficient(bd):
    """Exact rational Galerkin: independent of the basis size, and -> -4/b (no shear thinning)
    in the Hookean limit b -> infinity."""
    for dim in (2, 3):
        assert bd.wi2_coefficient(dim, B, 4) == bd.wi2_coefficient(dim, B, 8)
        assert bd.wi2_coefficient(dim, 1e6) == pytest.approx(-4e-6, rel=1e-4)
    assert bd.wi2_coefficient(2, B) == pytest.approx(-0.0532898, rel=1e-5)
    assert bd.wi2_coefficient(3, B) == pytest.approx(-0.0498384, rel=1e-5)
