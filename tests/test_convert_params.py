"""``treesph convert-params RUN.param > run.toml``: stdout is the TOML and nothing else, the
ignored keys are log lines on stderr, and the TOML loads to the same configuration as the
.param run directly (and, for a small run, gives bitwise the same snapshots)."""

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from _io_builders import gadget_particles, write_gadget_hdf5
from treesph.cli import _load_params, main
from treesph.config import load_config

ROOT = Path(__file__).resolve().parents[1]
GALAXY_PARAM = ROOT / "problems" / "galaxy.param"


def _convert(capsys, param):
    code = main(["convert-params", str(param)])
    out, err = capsys.readouterr()
    return code, out, err


def test_galaxy_param_converts_to_the_same_config(tmp_path, capsys, monkeypatch):
    code, out, err = _convert(capsys, GALAXY_PARAM)
    assert code == 0
    tomllib.loads(out)  # stdout is TOML, nothing else
    # the ignored keys are logged on stderr, one line each, and are not in the TOML
    for key in ("BufferSize", "PartAllocFactor", "TimeLimitCPU", "SnapFormat", "ICFormat"):
        assert f"GADGET parameter {key} = " in err and "ignored" in err, key
        assert key not in out, key
    assert all(line.startswith("treesph: ") for line in err.splitlines())
    # Saved elsewhere and loaded from there: the relative InitCondFile of galaxy.param was made
    # absolute, so it still names the same file.
    saved = tmp_path / "elsewhere" / "run.toml"
    saved.parent.mkdir()
    saved.write_text(out)
    monkeypatch.chdir(ROOT)  # where `treesph run problems/galaxy.param` is run from
    direct = _load_params(str(GALAXY_PARAM), [])
    assert load_config(saved) == direct
    assert Path(direct.ics.file).is_absolute()
    assert Path(direct.ics.file).resolve() == (ROOT.parent / "shared" / "data"
                                               / "galaxy_littleendian.dat").resolve()


# A GADGET-2 run of its own: HDF5 ICs (ICFormat 3, so ".hdf5" is appended to InitCondFile),
# a relative IC path, an output list, per-type softenings, memory keys to ignore.
SYNTHETIC = """\
% a small two-type run
InitCondFile        ics/tiny
OutputDir           {out}
SnapshotFileBase    snap
ICFormat            3
SnapFormat          3
TimeBegin           0.0
TimeMax             0.04
OutputListOn        1
OutputListFilename  outputs.txt
TimeBetSnapshot     0.1
TimeOfFirstSnapshot 0.0
MaxSizeTimestep     0.01
MinSizeTimestep     0
ErrTolIntAccuracy   0.025
ErrTolTheta         0.6
TypeOfOpeningCriterion 0
ErrTolForceAcc      0.005
SofteningHalo       0.05
SofteningDisk       0.02
GravityConstantInternal 1.0
ComovingIntegrationOn 0
PeriodicBoundariesOn 0
BufferSize          25
PartAllocFactor     1.5
TreeAllocFactor     0.8
"""


def _synthetic(tmp_path):
    run = tmp_path / "gadget_run"
    (run / "ics").mkdir(parents=True)
    write_gadget_hdf5(run / "ics" / "tiny.hdf5", gadget_particles([0, 48, 16, 0, 0, 0], seed=5))
    (run / "outputs.txt").write_text("% output times\n0.0\n0.02\n")
    param = run / "tiny.param"
    param.write_text(SYNTHETIC.format(out=tmp_path / "gadget_out"))
    return param


def test_synthetic_param_same_config_and_same_run(tmp_path, capsys):
    from treesph.simulation import Simulation

    param = _synthetic(tmp_path)
    code, out, err = _convert(capsys, param)
    assert code == 0, err
    doc = tomllib.loads(out)
    assert doc["ics"]["file"] == str(param.parent / "ics" / "tiny.hdf5")
    assert doc["gravity"]["softening_by_type"] == [0.0, 0.05, 0.02, 0.0, 0.0, 0.0]
    assert "BufferSize" in err and "BufferSize" not in out
    toml = tmp_path / "run.toml"
    toml.write_text(out)
    from_toml = load_config(toml)
    direct = _load_params(str(param), [])
    assert from_toml == direct
    assert direct.output.times == [0.0, 0.02, 0.04]  # the list, plus GADGET's TimeMax
    # The same config runs to the same snapshots, bitwise (same process, same threads).
    paths = []
    for cfg, name in ((direct, "a"), (from_toml, "b")):
        summary = Simulation.from_config(cfg, output_dir=tmp_path / name).run()
        paths.append([Path(p) for p in summary.snapshots])
    assert [p.name for p in paths[0]] == ["snap_000.hdf5", "snap_001.hdf5", "snap_002.hdf5"]
    for a, b in zip(*paths):
        with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
            for t in ("PartType1", "PartType2"):
                for name in fa[t]:
                    assert np.array_equal(fa[t][name][()], fb[t][name][()]), (a.name, t, name)


@pytest.mark.parametrize("text,fragment", [
    ("ErrTolThetaa 0.5\n", "ErrTolThetaa"),
    ("PeriodicBoundariesOn 1\n", "BoxSize"),
    ("TimeMax 1.0\nTimeMax 2.0\n", "given twice"),
])
def test_bad_param_files_exit_2_with_one_line_and_no_toml(tmp_path, capsys, text, fragment):
    param = tmp_path / "bad.param"
    param.write_text(text)
    code, out, err = _convert(capsys, param)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and "bad.param" in lines[0]


def test_missing_param_file(tmp_path, capsys):
    code, out, err = _convert(capsys, tmp_path / "nope.param")
    assert code == 2 and out == "" and "nope.param" in err


def test_a_config_treesph_would_refuse_is_not_printed(tmp_path, capsys):
    """No InitCondFile: the run has no initial conditions, so `treesph run` refuses it; so
    does the converter."""
    param = tmp_path / "partial.param"
    param.write_text("ErrTolTheta 0.5\nSofteningHalo 0.1\n")
    code, out, err = _convert(capsys, param)
    assert code == 2 and out == "" and "ics.type is required" in err


def test_run_with_a_damaged_ic_file_is_bad_input(tmp_path, capsys):
    """`treesph run` on a .param whose IC file is damaged: one line naming it, status 2."""
    param = _synthetic(tmp_path)
    ic = param.parent / "ics" / "tiny.hdf5"
    with h5py.File(ic, "r+") as f:
        f["PartType1/Masses"][0] = -1.0
    assert main(["run", str(param)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert "tiny.hdf5" in lines[-1] and "PartType1/Masses" in lines[-1]
    assert lines[-1].startswith("treesph: error: ")
