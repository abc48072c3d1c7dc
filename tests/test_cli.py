"""The ``treesph`` command line: run, info, overrides, errors (in-process and as a process)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import treesph
from treesph import read_snapshot
from treesph.cli import main
from treesph.diagnostics import COLUMNS, read_diagnostics

# A circular binary: G = m1 = m2 = a = 1, period P = 2 pi sqrt(1/2); the run goes to P/2.
TINY = """\
[run]
name = "tiny"

[ics]
type = "kepler"
[ics.params]
e = 0.0

[gravity]
method = "direct"
softening = 0.01

[timestepping]
t_end = 2.221441469079183    # P / 2
dt_max = 0.1388400918174489  # P / 32

[output]
times = [0.0, 1.0, 2.221441469079183]
"""
P_HALF = 2.221441469079183


@pytest.fixture()
def params(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def _env():
    env = dict(os.environ)
    root = str(Path(treesph.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_run_in_process_writes_snapshots_and_diagnostics(params, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(params), "--output", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["diagnostics.csv", "restart", "snapshot_000.hdf5", "snapshot_001.hdf5",
                     "snapshot_002.hdf5"]  # restart/: the end-of-run checkpoint
    assert (out / "restart" / "checkpoint.hdf5").is_file()
    snap = read_snapshot(out / "snapshot_002.hdf5")
    assert snap.time == P_HALF
    # half an orbit of a circular binary (starting at (0.5, 0, 0), (-0.5, 0, 0)): the bodies
    # have swapped places, up to the leapfrog's phase error at ~64 steps per half orbit
    # (measured 3e-4; 1e-2 would still catch a wrong force or a missed output time)
    x = np.asarray(snap.halo.raw("Coordinates"))
    np.testing.assert_allclose(x, [[-0.5, 0, 0], [0.5, 0, 0]], atol=1e-2)
    d = read_diagnostics(out / "diagnostics.csv")
    assert list(d) == list(COLUMNS)
    err = capsys.readouterr().err
    assert "self-gravity: direct summation" in err  # what was switched on is logged
    assert "snapshot_002.hdf5" in err


def test_set_overrides_reach_the_run(params, tmp_path):
    out = tmp_path / "o2"
    rc = main(["run", str(params), "--output", str(out), "--set", "run.name=changed",
               "--set", "timestepping.t_end=1.0", "--set", "output.times=[0.0, 0.5, 1.0]",
               "--set", "gravity.softening=0.02"])
    assert rc == 0
    assert sorted(p.name for p in out.glob("snapshot_*.hdf5")) == \
        ["snapshot_000.hdf5", "snapshot_001.hdf5", "snapshot_002.hdf5"]
    snap = read_snapshot(out / "snapshot_002.hdf5")
    assert snap.time == 1.0
    assert snap.parameters["run.name"] == "changed"
    assert snap.parameters["gravity.softening"] == 0.02
    np.testing.assert_array_equal(snap.halo.raw("Softenings"), [0.02, 0.02])


def test_bad_key_exits_2_with_one_line(params, tmp_path, capsys):
    rc = main(["run", str(params), "--output", str(tmp_path / "x"),
               "--set", "gravity.thetta=0.7"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "gravity.thetta" in err[0] and "did you mean 'theta'" in err[0]
    assert not (tmp_path / "x").exists()  # nothing written for a run that never started
    assert main(["run", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err


def test_info_prints_the_summary(params, tmp_path, capsys):
    out = tmp_path / "o3"
    assert main(["run", str(params), "--output", str(out), "--quiet"]) == 0
    assert capsys.readouterr().err == ""  # --quiet: nothing below a warning
    assert main(["info", str(out / "snapshot_001.hdf5")]) == 0
    text = capsys.readouterr().out
    assert "GADGET-style HDF5 snapshot" in text and "time 1" in text
    assert "halo" in text and "2" in text
    assert main(["info", str(out / "nope.hdf5")]) == 2


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"treesph {treesph.__version__}"


def test_python_m_treesph_as_a_process(params, tmp_path):
    """``python -m treesph`` in a fresh process: run with --threads, info, a bad key (one
    line on stderr, status 2, no traceback), and no progress bar when stderr is a pipe."""
    out = tmp_path / "proc"
    env = _env()
    r = subprocess.run([sys.executable, "-m", "treesph", "run", str(params), "--output",
                        str(out), "--threads", "1", "--set", "timestepping.t_end=1.0",
                        "--set", "output.times=[0.0, 1.0]"],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "treesph: run 'tiny'" in r.stderr
    assert "%|" not in r.stderr  # tqdm draws only on a terminal
    assert read_snapshot(out / "snapshot_001.hdf5").parameters["run.threads"] == 1
    r = subprocess.run([sys.executable, "-m", "treesph", "info",
                        str(out / "snapshot_001.hdf5")],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0 and "GADGET-style HDF5 snapshot" in r.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.replace("softening = 0.01", "softening = 0.01\nthetaa = 0.5"))
    r = subprocess.run([sys.executable, "-m", "treesph", "run", str(bad)],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "gravity.thetaa" in lines[0], r.stderr
    assert "Traceback" not in r.stderr


GALAXY_IC = Path(__file__).resolve().parents[2] / "shared" / "data" / "galaxy_littleendian.dat"
MINI_PARAM = """\
% GADGET-2 style: tag value [comment]; the tags treesph needs, GADGET-2's galaxy example
InitCondFile       {ic}
OutputDir          {out}
SnapshotFileBase   snap
ICFormat           1
TimeBegin          0.0
TimeMax            0.01        % one MaxSizeTimestep
TimeBetSnapshot    0.01
TimeOfFirstSnapshot 0
ErrTolIntAccuracy  0.025
MaxSizeTimestep    0.01
MinSizeTimestep    0.0
ErrTolTheta        0.5
TypeOfOpeningCriterion 1
ErrTolForceAcc     0.005
UnitLength_in_cm         3.085678e21   ;  1.0 kpc
UnitMass_in_g            1.989e43      ;  1.0e10 solar masses
UnitVelocity_in_cm_per_s 1e5
GravityConstantInternal  0
SofteningHalo      1.0
SofteningDisk      0.4
"""


@pytest.mark.skipif(not GALAXY_IC.is_file(), reason="shared/data/galaxy_littleendian.dat absent")
def test_run_a_gadget2_parameter_file(tmp_path, capsys):
    """DESIGN.md: GADGET-2 parameter files run as they are. The GADGET-2 galaxy ICs
    (format 1) with a run.param: snapshots named by SnapshotFileBase in OutputDir at
    TimeBetSnapshot, the GADGET types kept, the relative criterion switched on."""
    out = tmp_path / "galaxy"
    param = tmp_path / "run.param"
    param.write_text(MINI_PARAM.format(ic=GALAXY_IC, out=out))
    assert main(["run", str(param)]) == 0
    err = capsys.readouterr().err
    assert "a GADGET-2 parameter file" in err and "relative criterion" in err
    snap = read_snapshot(out / "snap_001.hdf5")
    assert snap.time == 0.01
    assert snap.counts == {1: 40000, 2: 20000}  # halo and disc, as in the IC file
    assert snap.parameters["gravity.criterion"] == "relative"
    # a bad tag is bad input: one line, status 2
    param.write_text(MINI_PARAM.format(ic=GALAXY_IC, out=out) + "ErrTolThetaa 0.5\n")
    assert main(["run", str(param)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "ErrTolThetaa" in lines[0]


def test_render_and_plot_energy_commands(params, tmp_path):
    out = tmp_path / "out"
    assert main(["run", str(params), "--output", str(out), "--quiet"]) == 0
    png = tmp_path / "img.png"
    assert main(["render", str(out / "snapshot_002.hdf5"), "--resolution", "64", "-o",
                 str(png), "--quiet"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot-energy", str(out)]) == 0
    assert (out / "energy.png").read_bytes()[:4] == b"\x89PNG"
    # bad input: exit 2 with one line, no file
    assert main(["render", str(tmp_path / "missing.hdf5"), "-o", str(tmp_path / "x.png")]) == 2
    assert not (tmp_path / "x.png").exists()
    assert main(["plot-energy", str(tmp_path / "nowhere")]) == 2


# ------------------------------------------------------------------ profile, movie, validate

def _plummer_snapshots(folder, n=3):
    """A Plummer sphere (kpc, 1e10 Msun) written n times at t = 0, 1, 2 (no run needed)."""
    from treesph.ics import plummer
    from treesph.io import write_snapshot
    from treesph.units import UnitSystem

    folder.mkdir()
    p = plummer(600, seed=3, r_max=5.0)
    us = UnitSystem(length="1 kpc", mass="1e10 Msun", velocity="1 km/s")
    for k in range(n):
        write_snapshot(folder / f"snapshot_{k:03d}.hdf5", p, time=float(k), units=us)
    return folder


def test_profile_and_movie_commands(tmp_path, capsys):
    import json

    from PIL import Image

    run = _plummer_snapshots(tmp_path / "run")
    png, js = tmp_path / "prof.png", tmp_path / "prof.json"
    assert main(["profile", str(run / "snapshot_000.hdf5"), "--bins", "10", "--r-min",
                 "0.05 kpc", "--r-max", "5", "-o", str(png), "--json", str(js),
                 "--quiet"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    d = json.loads(js.read_text())
    assert d["kind"] == "radial" and len(d["x"]) == 10 and d["x_unit"] == "kpc"
    assert main(["profile", str(run / "snapshot_000.hdf5"), "--kind", "cylindrical",
                 "--field", "v_phi", "--axis", "0,0,1", "--linear", "-o",
                 str(tmp_path / "vphi.png"), "--quiet"]) == 0
    # bad input: exit 2 with one line, no file
    capsys.readouterr()
    assert main(["profile", str(run / "snapshot_000.hdf5"), "--field", "nope", "-o",
                 str(tmp_path / "x.png")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "x.png").exists()

    frames = tmp_path / "frames"
    assert main(["movie", str(run), "--resolution", "24", "-o", str(frames),
                 "--quiet"]) == 0
    cmd = capsys.readouterr().out.strip()
    assert cmd.startswith("ffmpeg ") and "frame_%04d.png" in cmd  # printed for the user
    names = sorted(p.name for p in frames.glob("frame_*.png"))
    assert names == ["frame_0000.png", "frame_0001.png", "frame_0002.png"]
    sizes = {Image.open(frames / n).size for n in names}
    assert len(sizes) == 1  # frames of one size, for ffmpeg
    scales = {(Image.open(frames / n).text["treesph:vmin"],
               Image.open(frames / n).text["treesph:vmax"]) for n in names}
    assert len(scales) == 1  # and one colour scale
    assert main(["movie", str(tmp_path / "nowhere")]) == 2


def test_validate_smoke_reports_and_skips_missing_scripts(tmp_path, capsys):
    """``treesph validate --smoke`` on two problems: the report has each problem's figure,
    error figures, timing and reproducing command; a registered problem whose analysis script
    is missing is skipped with a note instead of failing the suite; a bad name is bad input."""
    import json
    import runpy

    root = Path(treesph.__file__).resolve().parent.parent
    if not (root / "analysis" / "validate.py").is_file():
        pytest.skip("no source checkout")
    out = tmp_path / "report"
    assert main(["validate", "--smoke", "--problems", "sod", "kepler", "--output",
                 str(out), "--quiet"]) == 0
    text = (out / "validation_smoke.md").read_text()
    for needle in ("## sod", "## kepler", "L1(rho), binned", "relative orbit",
                   "treesph run problems/sod.toml", "treesph validate --smoke --problems sod",
                   "figures/validation_smoke_sod.png", "updates per second"):
        assert needle in text, needle
    assert (out / "figures" / "validation_smoke_sod.png").read_bytes()[:4] == b"\x89PNG"
    rows = json.loads((out / "figures" / "validation_smoke.json").read_text())["rows"]
    by = {r["problem"]: r for r in rows}
    assert by["sod"]["wall_s"] > 0 and by["sod"]["updates_per_s"] > 0
    assert by["kepler"]["metrics"]["max |r - r_IAS15| / a (relative orbit)"] < 1e-3
    # a registered problem whose analysis script is missing (here: a folder without any) is
    # skipped with a note, whatever the checkout holds; so is one made for --full only
    mod = runpy.run_path(str(root / "analysis" / "validate.py"))
    for name in ("sod", "disc", "ring"):
        reason = mod["_skip_reason"](mod["BY_NAME"][name], "smoke", tmp_path, tmp_path)
        assert f"analysis/{name}.py is not there" in reason
    assert mod["_skip_reason"](mod["BY_NAME"]["evrard_gadget"], "quick", root / "analysis",
                               root.parent / "shared" / "data") is not None  # --full only
    assert main(["validate", "--smoke", "--problems", "nosuch", "--output", str(out)]) == 2
    assert "unknown" in capsys.readouterr().err
