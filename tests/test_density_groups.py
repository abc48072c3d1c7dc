"""The density's walk groups and subgroups (treesph.hydro.sph.DENSITY_GROUP / _SUBGROUP).

Each target's local list is every candidate within its own search radius, in tree order, at
the same image: neither the size of the walk groups nor the cut of a group's list per
subgroup (treesph.tree.neighbours.within_box) may change it, so the results must be bitwise
the same for any grouping (to round-off in a periodic box, where the image a candidate is
stored at depends on its group). A candidate that a subgroup's box test wrongly dropped would
change that target's rho (and its neighbour count); the reference grouping here (subgroups
of one target, walk groups of 8) keeps no list longer than one target's needs.
"""

import numpy as np
import pytest

from treesph.hydro import density, sph
from treesph.ics.nbody import plummer

FIELDS = ("rho", "h", "omega", "drho_dh", "divv", "curl", "n_neighbours", "status")


def _run(monkeypatch, group, sub, pos, mass, vel, box, active):
    monkeypatch.setattr(sph, "DENSITY_GROUP", group)
    monkeypatch.setattr(sph, "DENSITY_SUBGROUP", sub)
    return density(pos, mass, vel=vel, box=box, tol=1e-8, active=active)


def _sets():
    rng = np.random.default_rng(11)
    pl = plummer(3000, seed=5)
    # 1200 particles in a thin periodic box: supports reach a good part of the box, so the
    # stored images are not every target's nearest (the min-image paths run)
    thin = rng.random((1200, 3)) * np.array([1.0, 1.0, 0.5])
    return {
        "Plummer, open": (pl.pos, pl.mass, rng.normal(size=(3000, 3)), None),
        "random, thin periodic box": (thin, rng.uniform(0.5, 1.5, 1200) / 1200,
                                      rng.normal(size=(1200, 3)), [1.0, 1.0, 0.5]),
    }


@pytest.mark.parametrize("name", ["Plummer, open", "random, thin periodic box"])
@pytest.mark.parametrize("partial", [False, True])
def test_density_is_independent_of_the_grouping(monkeypatch, name, partial):
    pos, mass, vel, box = _sets()[name]
    active = None
    if partial:  # block steps: a scattered third of the particles active
        active = np.random.default_rng(2).random(len(pos)) < 0.33
    ref = _run(monkeypatch, 8, 1, pos, mass, vel, box, active)
    assert np.all(ref.status[ref.status >= 0] == 0)
    for group, sub in ((64, 12), (128, 128), (32, 4)):
        res = _run(monkeypatch, group, sub, pos, mass, vel, box, active)
        for f in FIELDS:
            a, b = getattr(res, f), getattr(ref, f)
            if box is None or f in ("n_neighbours", "status"):
                # the same terms in the same order at the same positions: bitwise equal
                assert np.array_equal(a, b), (group, sub, f)
            else:
                # periodic: a candidate may be stored at another image (the one nearest
                # another group's centre) and brought back by +-L, which rounds its
                # separation differently: round-off only (1e-16 per term, 1e-12 bound)
                scale = np.abs(b).max() if f in ("divv", "curl", "drho_dh") else np.abs(b)
                assert np.all(np.abs(a - b) <= 1e-12 * scale), (group, sub, f)
