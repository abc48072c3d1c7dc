"""The analysis scripts (analysis/*.py) as modules for the tests that measure runs with them,
so that tests and documented numbers are computed the same way."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
ANALYSIS = ROOT / "analysis"
PROBLEMS = ROOT / "problems"


def load_analysis(name: str):
    """analysis/<name>.py as a fresh module (analysis/ on sys.path for its own imports)."""
    if str(ANALYSIS) not in sys.path:
        sys.path.insert(0, str(ANALYSIS))
    spec = importlib.util.spec_from_file_location(f"_analysis_{name}", ANALYSIS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def momentum_ratio(summary, *, change: bool = False) -> float:
    """max over the run's diagnostics rows of |sum m v| (or, with ``change``, of
    |p(t) - p(0)|), over sum m|v| of its last snapshot: momentum conservation in units of the
    run's own momentum scale."""
    common = load_analysis("_hydro_common")
    d = common.read_diagnostics(summary.diagnostics)
    p = np.stack([d[k] - (d[k][0] if change else 0.0) for k in ("p_x", "p_y", "p_z")])
    gas = common.load_gas(summary.snapshots[-1])
    scale = float(np.sum(gas["mass"] * np.linalg.norm(gas["vel"], axis=1)))
    return float(np.max(np.sqrt(np.sum(p * p, axis=0)))) / scale
