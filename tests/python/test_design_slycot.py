"""Cross-check of the Rust design against SLICOT: the same lifted plant, exported by
`sdrelay plant`, bisected with SB10DD (with closed-loop verification by AB13DD) gives the same
optimal gamma as the Rust synthesis, both on the true relay plant (alpha = 300) and on the
plant without loop-back (the Youla problem the Rust design solves)."""

import pytest

import slycot_pipeline as sp


@pytest.mark.parametrize("pulse", ["square", "rrc"])
def test_gamma_matches_sb10dd_bisection(pulse):
    rust = sp.sdrelay_json("design", "--pulse", pulse, "--n", "16", "--fine-n", "0", "--json")
    assert rust["closed_loop_hinf"] <= rust["gamma"] * (1 + 1e-6)
    exported = sp.sdrelay_json("plant", "--pulse", pulse, "--n", "16")
    for which in ["plant", "plant_without_loop_back"]:
        gamma, norm, _steps = sp.design(sp.plant_matrices(exported[which]))
        assert norm <= gamma * (1 + 1e-6)
        assert abs(gamma - rust["gamma"]) <= 1e-4 * rust["gamma"], (which, gamma, rust["gamma"])


def test_rust_closed_loop_norm_matches_ab13dd():
    """The Rust closed-loop norm, recomputed by SLICOT on the exported plant and controller."""
    import numpy as np

    rust = sp.sdrelay_json("design", "--pulse", "square", "--n", "8", "--fine-n", "0", "--json")
    g = sp.plant_matrices(sp.sdrelay_json("plant", "--pulse", "square", "--n", "8")["plant"])
    k = rust["controller"]
    acl, bcl, ccl, dcl = sp.close_loop(g, *(np.array(k[x], dtype=float) for x in "abcd"))
    assert max(abs(np.linalg.eigvals(acl))) == pytest.approx(rust["spectral_radius"], rel=1e-8)
    assert sp.hinf_norm_ab13dd(acl, bcl, ccl, dcl) == pytest.approx(rust["closed_loop_hinf"], rel=1e-6)
