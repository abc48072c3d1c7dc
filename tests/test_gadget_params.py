"""GADGET-2 parameter files: parsing as GADGET-2 does, mapping to treesph's config, errors."""

import logging
import math
import textwrap
from pathlib import Path

import pytest

from treesph.config import ConfigError, load_config
from treesph.gadget_params import GADGET2_KEYS, parse_gadget_params, read_gadget_params

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
GALAXY_IC = DATA / "galaxy_littleendian.dat"
EVRARD_IC = DATA / "evrard50k_littleendian.dat"

# GADGET-2's galaxy.param, with the values shared/data/README.md gives for the run
# (ErrTolTheta 0.5, relative criterion with ErrTolForceAcc 0.005, ErrTolIntAccuracy 0.025,
# MaxSizeTimestep 0.01, SofteningHalo 1.0 / SofteningDisk 0.4, TimeMax 3.0) and GADGET-2's
# comment styles ('%' lines, trailing '%' and ';' remarks).
GALAXY_PARAM = """\
%  Relevant files

InitCondFile  	   {ic}
OutputDir          ./galaxy/

EnergyFile         energy.txt
InfoFile           info.txt
TimingsFile        timings.txt
CpuFile            cpu.txt

RestartFile        restart
SnapshotFileBase   snapshot

OutputListFilename parameterfiles/output_list.txt

% CPU time -limit

TimeLimitCPU      36000  % = 10 hours
ResubmitOn        0
ResubmitCommand   my-scriptfile

% Code options

ICFormat                 1
SnapFormat               1
ComovingIntegrationOn    0

TypeOfTimestepCriterion  0
OutputListOn             0
PeriodicBoundariesOn     0

%  Caracteristics of run

TimeBegin           0.0        % Begin of the simulation
TimeMax	            3.0        % End of the simulation

Omega0	              0
OmegaLambda           0
OmegaBaryon           0
HubbleParam         1.0
BoxSize               0

% Output frequency

TimeBetSnapshot        0.5
TimeOfFirstSnapshot    0

CpuTimeBetRestartFile     36000.0    ; here in seconds
TimeBetStatistics         0.05

NumFilesPerSnapshot       1
NumFilesWrittenInParallel 1

% Accuracy of time integration

ErrTolIntAccuracy      0.025
CourantFac             0.15
MaxSizeTimestep       0.01
MinSizeTimestep       0.0

% Tree algorithm, force accuracy, domain update frequency

ErrTolTheta            0.5
TypeOfOpeningCriterion 1
ErrTolForceAcc         0.005
TreeDomainUpdateFrequency    0.1
MaxRMSDisplacementFac  0.2

%  Further parameters of SPH

DesNumNgb              50
MaxNumNgbDeviation     2
ArtBulkViscConst       0.8
InitGasTemp            0          % always ignored if set to 0
MinGasTemp             0

% Memory allocation

PartAllocFactor       1.5
TreeAllocFactor       0.8
BufferSize            25          % in MByte

% System of units

UnitLength_in_cm         3.085678e21        ;  1.0 kpc
UnitMass_in_g            1.989e43           ;  1.0e10 solar masses
UnitVelocity_in_cm_per_s 1e5                ;  1 km/sec
GravityConstantInternal  0

% Softening lengths

MinGasHsmlFractional 0.25

SofteningGas       0
SofteningHalo      1.0
SofteningDisk      0.4
SofteningBulge     0
SofteningStars     0
SofteningBndry     0

SofteningGasMaxPhys       0
SofteningHaloMaxPhys      1.0
SofteningDiskMaxPhys      0.4
SofteningBulgeMaxPhys     0
SofteningStarsMaxPhys     0
SofteningBndryMaxPhys     0
"""

# GADGET-2's gassphere.param style, with the Evrard run's values from shared/data/README.md:
# dimensionless (unit numbers 1, G = 1), SPH parameters given.
EVRARD_PARAM = """\
InitCondFile       {ic}
OutputDir          out
SnapshotFileBase   snapshot
ICFormat           1
ComovingIntegrationOn 0
PeriodicBoundariesOn  0
TimeBegin          0.0
TimeMax            0.8
TimeBetSnapshot    0.3
TimeOfFirstSnapshot 0
ErrTolIntAccuracy  0.05
CourantFac         0.1
MaxSizeTimestep    0.02
MinSizeTimestep    0
ErrTolTheta        0.5
TypeOfOpeningCriterion 1
ErrTolForceAcc     0.005
DesNumNgb          50
MaxNumNgbDeviation 1
ArtBulkViscConst   0.8
InitGasTemp        0
MinGasTemp         0
MinGasHsmlFractional 0.0
UnitLength_in_cm   1
UnitMass_in_g      1
UnitVelocity_in_cm_per_s 1
GravityConstantInternal 1
SofteningGas       0.001235
SofteningHalo      0
SofteningDisk      0
SofteningBulge     0
SofteningStars     0
SofteningBndry     0
"""


def galaxy(ic=GALAXY_IC, **replace):
    text = GALAXY_PARAM.format(ic=ic)
    for key, value in replace.items():
        lines = [ln for ln in text.splitlines() if not ln.split()[:1] == [key]]
        if value is not None:
            lines.append(f"{key} {value}")
        text = "\n".join(lines) + "\n"
    return text


def test_galaxy_param_maps_and_loads(tmp_path):
    path = tmp_path / "galaxy.param"
    path.write_text(galaxy())
    gp = read_gadget_params(path)
    d = gp.to_treesph_dict()
    cfg = load_config(d)  # the whole point: treesph's own loader accepts it
    assert cfg.ics.type == "file" and cfg.ics.file == str(GALAXY_IC)
    assert cfg.gravity.theta == 0.5
    assert cfg.gravity.criterion == "relative" and cfg.gravity.alpha == 0.005
    assert cfg.gravity.kernel == "spline"
    assert cfg.timestepping.eta == 0.025 and cfg.timestepping.dt_max == 0.01
    assert cfg.timestepping.t_begin == 0.0 and cfg.timestepping.t_end == 3.0
    # GADGET-2 writes snapshots at 0, 0.5, ..., 3.0 (TimeMax is a whole number of steps).
    assert cfg.output.times == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0], abs=1e-12)
    assert cfg.output.dir == "./galaxy/" and cfg.output.snapshot_base == "snapshot"
    assert cfg.run.name == "galaxy"
    # Units: 1 kpc, 1.989e43 g, 1 km/s; G from astropy, GADGET-2's 43007.1 up to its older
    # G and Msun (3.5e-4 relative; 1e-3 allows for neither).
    assert (1.0 * cfg.units.unit_length).to_value("cm") == pytest.approx(3.085678e21,
                                                                          rel=1e-12)
    assert cfg.units.G == pytest.approx(43007.1, rel=1e-3)
    # The per-type softenings are kept; the scalar is the largest among the IC's types
    # (halo 1.0, disc 0.4), since the IC holds types 1 and 2.
    assert gp.types_present == (1, 2)
    assert gp.softening_by_type == (0.0, 1.0, 0.4, 0.0, 0.0, 0.0)
    assert cfg.gravity.softening == 1.0
    # ... and the run gets them per type (GADGET-2 softens a pair with the larger of the two)
    assert cfg.gravity.softening_by_type == [0.0, 1.0, 0.4, 0.0, 0.0, 0.0]
    assert list(gp.softening_for([1, 2, 2])) == [1.0, 0.4, 0.4]
    assert any("softening" in n for n in gp.notes)
    # SPH parameters in GADGET's meaning.
    h = gp.hydro
    assert h["h_definition"] == "support_radius" and h["courant"] == 0.15
    assert h["n_ngb"] == 50 and h["n_ngb_tolerance"] == 2 and h["alpha_visc"] == 0.8
    # h = eta (m/rho)^(1/3) with N = 4/3 pi h^3 rho / m: eta = (3 N / 4 pi)^(1/3).
    assert 4.0 / 3.0 * math.pi * h["eta"] ** 3 == pytest.approx(50, rel=1e-12)


def test_galaxy_ignored_keys_are_listed_and_logged(caplog):
    with caplog.at_level(logging.INFO, logger="treesph.gadget_params"):
        gp = parse_gadget_params(galaxy())
    ignored = dict(gp.ignored)
    for key in ("BufferSize", "PartAllocFactor", "TreeAllocFactor", "CpuTimeBetRestartFile",
                "ResubmitOn", "SnapFormat", "NumFilesPerSnapshot", "TimeLimitCPU",
                "TreeDomainUpdateFrequency", "EnergyFile", "OutputListFilename", "BoxSize",
                "Omega0", "SofteningHaloMaxPhys"):
        assert key in ignored, key
    assert "BufferSize" in caplog.text and "ignored" in caplog.text
    # Everything given is either mapped or listed as ignored, and nothing twice.
    assert len(ignored) == len(gp.ignored)
    assert set(gp.values) == set(GADGET2_KEYS)  # this fixture holds every GADGET-2 tag


def test_to_toml_loads_to_the_same_config(tmp_path):
    gp = parse_gadget_params(galaxy(), source=str(tmp_path / "galaxy.param"))
    text = gp.to_toml()
    assert "BufferSize" in text and "n_ngb = 50.0" in text  # as comments
    path = tmp_path / "run.toml"
    path.write_text(text)
    from_toml = load_config(path)
    assert from_toml == load_config(gp.to_treesph_dict())


def test_evrard_param_is_dimensionless_with_g_1():
    gp = parse_gadget_params(EVRARD_PARAM.format(ic=EVRARD_IC))
    cfg = load_config(gp.to_treesph_dict())
    assert cfg.units.is_dimensionless and cfg.units.G == 1.0
    assert any("GravityConstantInternal" in n for n in gp.notes)
    assert gp.types_present == (0,)
    assert cfg.gravity.softening == 0.001235  # only gas is present
    # 0, 0.3, 0.6 and GADGET-2's last snapshot at TimeMax = 0.8.
    assert cfg.output.times == pytest.approx([0.0, 0.3, 0.6, 0.8], abs=1e-12)
    assert cfg.timestepping.dt_max == 0.02 and cfg.timestepping.eta == 0.05
    assert gp.hydro["courant"] == 0.1 and gp.hydro["n_ngb_tolerance"] == 1.0


def test_first_snapshot_before_begin_and_min_timestep():
    gp = parse_gadget_params(galaxy(TimeBegin=0.3, TimeOfFirstSnapshot=0.0, TimeBetSnapshot=0.25,
                                    MinSizeTimestep="1e-14"))
    cfg = load_config(gp.to_treesph_dict())
    # GADGET-2 skips output times before TimeBegin: 0.5, 0.75, ..., 3.0.
    assert cfg.output.times[0] == pytest.approx(0.5, abs=1e-12)
    assert cfg.output.times[-1] == 3.0 and len(cfg.output.times) == 11
    # dt_min = 1e-14 lies below dt_max 2**-30: the bin hierarchy is deepened to reach it.
    assert cfg.timestepping.dt_min == 1e-14
    assert cfg.timestepping.dt_max * 2.0 ** -cfg.timestepping.max_bins <= 1e-14


def test_output_list(tmp_path):
    (tmp_path / "outputs.txt").write_text("0.7\n0.2\n% comment\n1.5\n")
    gp = parse_gadget_params(galaxy(OutputListOn=1, OutputListFilename="outputs.txt"),
                             base_dir=tmp_path)
    cfg = load_config(gp.to_treesph_dict())
    assert cfg.output.times == [0.2, 0.7, 1.5, 3.0]
    with pytest.raises(ConfigError, match="OutputListFilename.*does not exist"):
        parse_gadget_params(galaxy(OutputListOn=1, OutputListFilename="none.txt"),
                            base_dir=tmp_path)


def test_hdf5_ics_get_the_suffix_gadget_adds():
    gp = parse_gadget_params(galaxy(ic="ics/run", ICFormat=3))
    assert gp.to_treesph_dict()["ics"]["file"] == "ics/run.hdf5"
    assert gp.types_present is None and any("could not be read" in n for n in gp.notes)


def test_init_gas_temp_is_converted_with_gadget_mu():
    gp = parse_gadget_params(galaxy(InitGasTemp=1e4, MinGasTemp=20))
    # u = k T / ((gamma - 1) mu m_p), neutral gas mu = 4 / (1 + 3 X) = 1.2195 (X = 0.76):
    # 1e4 K -> 1.0152e12 erg/g = 101.52 (km/s)^2; 1e-3 relative covers the constants.
    assert gp.hydro["init_temperature_K"] == 1e4
    assert gp.hydro["init_u"] == pytest.approx(101.52, rel=1e-3)
    assert gp.hydro["min_u"] == pytest.approx(101.52 * 20 / 1e4, rel=1e-3)
    # Above 1e4 K GADGET-2 takes fully ionised gas, mu = 4 / (8 - 5 (1 - X)) = 0.5882.
    hot = parse_gadget_params(galaxy(InitGasTemp=2e4)).hydro["init_u"]
    assert hot == pytest.approx(2 * 101.52 * 1.2195 / 0.5882, rel=1e-3)


# --------------------------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------------------------

def err(text, *fragments, key=None):
    with pytest.raises(ConfigError) as exc:
        parse_gadget_params(text, source="run.param")
    msg = str(exc.value)
    for frag in fragments:
        assert frag in msg, (frag, msg)
    if key is not None:
        assert exc.value.key == key
    return exc.value


def test_unknown_key_names_it_and_suggests():
    e = err(galaxy() + "ErrTolThetaa 0.7\n", "ErrTolThetaa", "run.param:", "ErrTolTheta",
            key="ErrTolThetaa")
    assert "unknown" in str(e)


def test_comoving_periodic_param_maps_to_cosmology_and_box():
    text = galaxy(ComovingIntegrationOn=1, PeriodicBoundariesOn=1, BoxSize=50000.0,
                  Omega0=0.3, OmegaLambda=0.7, OmegaBaryon=0.04, HubbleParam=0.7,
                  TimeBegin=0.02, TimeMax=1.0, TimeOfFirstSnapshot=0.1, TimeBetSnapshot=2.0)
    gp = parse_gadget_params(text, source="box.param")
    d = gp.to_treesph_dict()
    assert d["cosmology"] == {"enabled": True, "omega0": 0.3, "omega_lambda": 0.7,
                              "omega_baryon": 0.04, "hubble_param": 0.7}
    assert d["gravity"]["box"] == 50000.0
    assert d["hydro"]["box"] == [50000.0] * 3  # the galaxy file has SPH keys
    # GADGET-2's comoving outputs: a_k = first * factor^k, and a last one at TimeMax
    assert d["output"]["times"] == pytest.approx([0.1, 0.2, 0.4, 0.8, 1.0], rel=1e-15)
    ignored = dict(gp.ignored)
    assert "comoving" in ignored["SofteningGasMaxPhys"]
    err(galaxy(PeriodicBoundariesOn=1, BoxSize=0), "BoxSize", key="BoxSize")
    err(galaxy(ComovingIntegrationOn=1, TimeBegin=0.1, TimeMax=1.0, TimeBetSnapshot=0.5),
        "TimeBetSnapshot", "> 1", key="TimeBetSnapshot")


def test_physics_treesph_cannot_honour_is_an_error():
    err(galaxy(TypeOfTimestepCriterion=1), "TypeOfTimestepCriterion",
        key="TypeOfTimestepCriterion")
    err(galaxy(TypeOfOpeningCriterion=2), "TypeOfOpeningCriterion", "geometric",
        key="TypeOfOpeningCriterion")


def test_bad_values_and_lines():
    err(galaxy(TimeMax="soon"), "TimeMax", "'soon'", "a number", key="TimeMax")
    err(galaxy(ICFormat=1.5), "ICFormat", "an integer", key="ICFormat")
    err(galaxy(ErrTolTheta="nan"), "ErrTolTheta", "finite", key="ErrTolTheta")
    err(galaxy(SofteningHalo=-1), "SofteningHalo", ">= 0", key="SofteningHalo")
    err(galaxy() + "TimeMax 4.0\n", "TimeMax", "twice", "first on line", key="TimeMax")
    err(galaxy(DesNumNgb=None) + "DesNumNgb\n", "DesNumNgb has no value", key="DesNumNgb")
    err(galaxy() + "# a comment\n", "'%'")
    err(galaxy(UnitMass_in_g=None), "UnitMass_in_g", "missing")


def test_line_numbers_in_messages():
    text = textwrap.dedent("""\
        % header
        TimeMax 1.0
        Bogus 3
        """)
    err(text, "run.param:3", "Bogus")


def test_config_errors_surface_in_treesph_terms():
    gp = parse_gadget_params(galaxy(MaxSizeTimestep=None))
    with pytest.raises(ConfigError, match="timestepping.dt_max is required"):
        load_config(gp.to_treesph_dict())


def test_read_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.param"):
        read_gadget_params(tmp_path / "nope.param")


def test_gas_in_the_ics_turns_sph_on_with_gadget_meanings(tmp_path):
    # GADGET-2's gassphere parameters on the shared 50k Evrard IC (gas only)
    ic = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / \
        "evrard50k_littleendian.dat"
    if not ic.exists():
        pytest.skip("shared data not present")
    text = (f"InitCondFile {ic}\nOutputDir {tmp_path}\nTimeBegin 0\nTimeMax 0.8\n"
            "TimeBetSnapshot 0.1\nTimeOfFirstSnapshot 0\nErrTolTheta 0.5\n"
            "TypeOfOpeningCriterion 1\nErrTolForceAcc 0.005\nErrTolIntAccuracy 0.05\n"
            "CourantFac 0.1\nMaxSizeTimestep 0.02\nMinSizeTimestep 0\nDesNumNgb 50\n"
            "MaxNumNgbDeviation 1\nArtBulkViscConst 0.8\nSofteningGas 0.001235\n"
            "SofteningGasMaxPhys 0.001235\nGravityConstantInternal 1\n")
    gp = parse_gadget_params(text, base_dir=tmp_path)
    hy = gp.to_treesph_dict()["hydro"]
    assert hy["enabled"] is True
    assert hy["n_ngb"] == 50 and hy["courant"] == 0.1 and hy["alpha_visc"] == 0.8
    cfg = load_config(gp.to_treesph_dict())
    assert cfg.hydro.enabled and cfg.hydro.n_ngb == 50
    assert cfg.gravity.softening == pytest.approx(0.001235)
