"""Advection of a top-hat in pressure equilibrium (issue 9): no numerical diffusion, Galilean
invariance, and better than grid advection at equal resolution (one crossing, small N)."""

from __future__ import annotations


import pytest

from _analysis import load_analysis  # noqa: E402


_load = load_analysis  # analysis/<name>.py as a module


@pytest.fixture(scope="module")
def one_crossing(tmp_path_factory):
    adv = _load("advection")
    out = tmp_path_factory.mktemp("adv") / "adv.png"
    assert adv.main(["--crossings", "1", "--n", "4", "--out", str(out)]) == 0
    import json

    return json.loads(out.with_suffix(".json").read_text())


def test_galilean_invariance(one_crossing):
    # the moving box, shifted back by v t, against the box at rest: the same particles with
    # positions offset by v t, so only round-off of the offset positions enters the sums
    # (measured 6.6e-9 of the density after one crossing)
    assert one_crossing["galilean_max_binned_diff"] < 1e-6
    m, r = one_crossing["sph"]["moving"], one_crossing["sph"]["at rest"]
    assert m["l1"] == pytest.approx(r["l1"], rel=1e-6)


def test_no_numerical_diffusion_and_beats_grids(one_crossing):
    m = one_crossing["sph"]["moving"]
    # the SPH sum smooths the jump over ~h from the start; what is left of the evolution is the
    # contact's initial relaxation, the same at rest (measured L1 0.035 -> 0.057): bounded
    assert m["l1"] < 2.0 * m["l1_initial"]
    # edges stay about one h wide (measured 0.91 and 0.99 h; a diffusive scheme widens them
    # by sqrt(crossings x cells))
    assert max(m["edge_width_over_h"]) < 1.5
    g = one_crossing["grid_l1"]
    # at equal resolution (as many cells as particle layers) after one crossing: measured
    # SPH 0.057, MUSCL-minmod 0.091, upwind 0.199
    assert m["l1"] < g["muscl_minmod"] < g["upwind"]
    assert abs(m["energy_error"]) < 1e-3
