"""Movie frames (treesph.movie): one PNG per snapshot, equal sizes, one colour scale, the time
and redshift on each frame, the frame fixed or following particles, a GIF via Pillow."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from treesph import Particles
from treesph.io import write_snapshot
from treesph.movie import _AX_BOX, render_frames
from treesph.render import render_snapshot


def _gas(n_side=8, scale=1.0, shift=(0.0, 0.0, 0.0), seed=0):
    """A jittered lattice of gas in [-1, 1]^3 with its SmoothingLength and Density, so that
    rendering needs no neighbour search; ``scale`` multiplies every mass (and density)."""
    rng = np.random.default_rng(seed)
    g = (np.arange(n_side) + 0.5) / n_side * 2 - 1
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    pos = pos + rng.normal(scale=0.05 / n_side, size=pos.shape) + np.asarray(shift)
    N = len(pos)
    r = np.linalg.norm(pos - np.asarray(shift), axis=1)
    m = scale * np.exp(-r * r) / N
    return Particles(pos=pos, vel=np.zeros((N, 3)), mass=m, ptype=np.zeros(N, np.int8),
                     u=np.ones(N), rho=m * N / 8.0, h=np.full(N, 4.0 / n_side))


@pytest.fixture()
def run(tmp_path):
    """Three snapshots whose masses grow 1x, 2x, 3x at fixed positions: every image is the
    first times k, so frames scaled one by one would be identical."""
    d = tmp_path / "run"
    d.mkdir()
    for k in range(3):
        write_snapshot(d / f"snapshot_{k:03d}.hdf5", _gas(scale=k + 1.0), time=0.1 * k)
    return d


def _text(path):
    with Image.open(path) as im:
        im.load()
        return dict(im.text), im.size, np.asarray(im.convert("RGB"))


def test_frames_share_one_scale_and_size(run, tmp_path):
    size = (320, 288)
    frames = render_frames(run, resolution=32, size=size, out=tmp_path / "frames", width=2.4,
                           centre=[0, 0, 0])
    assert [f.name for f in frames] == ["frame_0000.png", "frame_0001.png", "frame_0002.png"]
    infos = [_text(f) for f in frames]
    for text, sz, _ in infos:
        assert sz == size  # every frame exactly the requested pixels
        assert text["treesph:vmin"] == infos[0][0]["treesph:vmin"]
        assert text["treesph:vmax"] == infos[0][0]["treesph:vmax"]
    assert [t["treesph:label"] for t, _, _ in infos] == ["t = 0", "t = 0.1", "t = 0.2"]
    # the scale spans both ends: vmax is the last frame's peak, which is 3x the first's
    c = [0.0, 0.0, 0.0]
    first, _ = render_snapshot(run / "snapshot_000.hdf5", resolution=32, width=2.4, center=c)
    last, _ = render_snapshot(run / "snapshot_002.hdf5", resolution=32, width=2.4, center=c)
    vmax = float(infos[0][0]["treesph:vmax"])
    assert vmax == pytest.approx(float(last.value.max()), rel=1e-12)
    assert vmax == pytest.approx(3 * float(first.value.max()), rel=1e-12)  # masses x3
    # and the pixels show it: the image centre gets brighter frame by frame (viridis' luminance
    # rises with the value), where per-frame autoscaling would give three identical frames
    left, bottom, w, h = _AX_BOX
    iy, ix = int(size[1] * (1 - bottom - h / 2)), int(size[0] * (left + w / 2))
    lum = [arr[iy, ix].astype(float) @ [0.299, 0.587, 0.114] for _, _, arr in infos]
    assert lum[0] < lum[1] < lum[2]
    man = json.loads((tmp_path / "frames" / "frames.json").read_text())
    assert man["vmax"] == vmax and len(man["frames"]) == 3 and "ffmpeg" in man["ffmpeg"]
    assert "frame_%04d.png" in man["ffmpeg"]


def test_given_scale_follow_gif_and_stale_frames(tmp_path):
    d = tmp_path / "moving"
    d.mkdir()
    for k in range(3):  # the blob moves along x; follow="com" keeps it centred
        write_snapshot(d / f"snapshot_{k:03d}.hdf5", _gas(shift=(0.5 * k, 0, 0)), time=k)
    out = tmp_path / "f"
    out.mkdir()
    (out / "frame_0007.png").write_bytes(b"old")  # left by a longer series
    frames = render_frames(d, resolution=24, size=(256, 256), vmin=1e-3, vmax=1.0,
                           follow="com", width=2.0, out=out, movie=tmp_path / "m.gif")
    assert not (out / "frame_0007.png").exists()
    texts = [_text(f) for f in frames]
    assert {t["treesph:vmin"] for t, _, _ in texts} == {"0.001"}
    assert {t["treesph:vmax"] for t, _, _ in texts} == {"1.0"}
    # followed, the frames see the same (shifted) blob: equal pixels in the image area
    left, bottom, w, h = _AX_BOX
    sl = (slice(int(256 * (1 - bottom - h)) + 2, int(256 * (1 - bottom)) - 2),
          slice(int(256 * left) + 2, int(256 * (left + w)) - 2))
    a0, a2 = texts[0][2][sl], texts[2][2][sl]
    assert np.mean(np.all(a0 == a2, axis=-1)) > 0.9  # the time label box differs, little else
    with Image.open(tmp_path / "m.gif") as gif:
        assert gif.n_frames == 3


def test_redshift_label_and_bad_input(tmp_path):
    d = tmp_path / "cosmo"
    d.mkdir()
    write_snapshot(d / "snapshot_000.hdf5", _gas(), time=0.5, redshift=1.0, omega0=0.3,
                   omega_lambda=0.7, hubble_param=0.7)
    f = render_frames(d, resolution=16, size=(200, 200))
    label = _text(f[0])[0]["treesph:label"]
    # a = 1/(1+z); the age of a flat LCDM universe without radiation (Omega_m 0.3, h = 0.7) is
    # t(a) = 2 / (3 H0 sqrt(OL)) asinh(sqrt(OL / Om) a^1.5); printed to 3 digits
    H0 = 70.0 / 3.0856775814913673e19 * 3.15576e16  # km/s/Mpc -> 1/Gyr
    age = 2 / (3 * H0 * np.sqrt(0.7)) * np.arcsinh(np.sqrt(0.7 / 0.3) * 0.5 ** 1.5)
    assert label == f"z = 1.000  (a = 0.5, t = {age:.3g} Gyr)"
    assert f[0].parent == d / "frames_density"
    with pytest.raises(FileNotFoundError, match="no run folder"):
        render_frames(tmp_path / "does_not_exist")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no snapshot_NNN.hdf5"):
        render_frames(tmp_path / "empty")
    with pytest.raises(ValueError, match="size"):
        render_frames(d, size=(201, 200))
    with pytest.raises(ValueError, match="follow"):
        render_frames(d, follow="com", centre=[0, 0, 0])
    with pytest.raises(ValueError, match="movie"):
        render_frames(d, movie=tmp_path / "m.avi")
    with pytest.raises(ValueError, match="follow: 1 of the ParticleIDs"):
        render_frames(d, follow=[10 ** 9], resolution=16, size=(200, 200))
