"""Mass-conserving fog transport (fogsim.physics.field.FogTransport, advect(scheme='conservative'),
FieldSequence on its conservative path): conservation in closed, periodic and obstacle boxes, the
open-boundary budget, translation, diffusion's variance growth, obstacles, determinism, winds."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.physics import Fog
from fogsim.physics.field import (
    FieldSequence,
    FogField,
    FogTransport,
    StaggeredWind,
    advect,
    divergence_free_wind,
    face_winds,
    fbm_banks,
    stokes_number,
    stokes_settling_velocity_m_per_s,
)

FOG = Fog.from_mor(100.0)
LO, HI = (-32.0, -24.0, 0.0), (32.0, 24.0, 12.0)
SHAPE = (12, 24, 32)  # voxels 2 x 2 x 1 m


def _blob(centre=(-8.0, 3.0, 6.0), width_m=4.0, shape=SHAPE) -> FogField:
    c = np.asarray(centre)
    return FogField.from_function(
        FOG, lambda x, y, z: np.exp(-((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2) / (2 * width_m ** 2)),
        LO, HI, shape)


def _noise(seed=0) -> FogField:
    banks = fbm_banks(FOG, np.random.default_rng(seed), shape=SHAPE, extent_m=32.0, top_m=12.0, bank_size_m=12.0)
    return FogField(FOG, banks.density, LO, HI)  # the tests' box


def _moments(f: FogField | np.ndarray, field: FogField) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(f.density if isinstance(f, FogField) else f, np.float64)
    x, y, z = field.cell_centres()
    m = d.sum()
    out, var = [], []
    for axis, c in ((2, x), (1, y), (0, z)):
        p = d.sum(axis=tuple(a for a in range(3) if a != axis)) / m
        mu = (p * c).sum()
        out.append(mu)
        var.append((p * (c - mu) ** 2).sum())
    return np.array(out), np.array(var)


def _rotation(omega=0.05, centre=(0.0, 0.0)):
    """Solid-body rotation about a vertical axis (divergence-free)."""
    def wind(x, y, z):
        return (-omega * (y - centre[1]) + 0 * x, omega * (x - centre[0]) + 0 * y, 0 * z)
    return wind


# -- conservation --------------------------------------------------------------------------------
@pytest.mark.parametrize("boundary,wind", [("closed", (3.0, -1.0, 0.4)), ("closed", "rotation"),
                                           ("periodic", (3.0, -1.0, 0.4)), ("periodic", "rotation")])
def test_mass_conserved_over_100_steps(boundary, wind):
    f = _noise(1)
    w = wind
    if wind == "rotation":  # solid-body rotation, made tangent to the walls of a closed box
        w = _rotation() if boundary == "periodic" else divergence_free_wind(f, _rotation(), boundary=boundary)
    tr = FogTransport(f, w, diffusion_m2_per_s=0.3, boundary=boundary)
    rho = tr.initial(f)
    m0 = tr.mass(rho)
    for _ in range(100):
        rho, inflow = tr.step_density(rho, 0.25)
        assert inflow == 0.0
    assert abs(tr.mass(rho) - m0) <= 1e-6 * m0
    assert rho.min() >= 0.0 and not np.allclose(rho, tr.initial(f))  # it moved, stayed positive
    # the public float32 path too: 100 calls of advect, each rounding to float32
    g = f
    for _ in range(100):
        g = advect(g, w, 0.25, 0.3, boundary=boundary, scheme="conservative")
    assert abs(g.density_integral_m3 - f.density_integral_m3) <= 1e-6 * f.density_integral_m3


@pytest.mark.parametrize("boundary", ["clamp", "zero"])
def test_open_boundary_mass_change_is_the_boundary_flux(boundary):
    f = _noise(2)
    tr = FogTransport(f, (4.0, 1.5, -0.2), diffusion_m2_per_s=0.2, boundary=boundary)
    rho = tr.initial(f)
    m0, total = tr.mass(rho), 0.0
    for _ in range(40):
        rho, q = tr.step_density(rho, 0.5)
        total += q
    assert abs(total) > 0.01 * m0  # fog really crossed the faces
    assert tr.mass(rho) - m0 == pytest.approx(total, rel=1e-9, abs=1e-9 * m0)
    if boundary == "zero":
        assert total < 0  # clear air flows in, fog flows out


def test_open_budget_of_a_blob_leaving_the_box():
    f = _blob(centre=(20.0, 0.0, 6.0))
    seq = FieldSequence(f, _rotation(0.0, (0, 0)), boundary="zero", clock_s=0.5)  # no wind: nothing moves
    assert seq.mass_m3(3.0) == pytest.approx(seq.mass_m3(0.0), rel=1e-12)
    seq = FieldSequence(f, lambda x, y, z: (3.0 + 0 * x, 0 * y, 0 * z), boundary="zero", clock_s=0.5)
    m0 = seq.mass_m3(0.0)
    assert seq.mass_m3(10.0) < 0.2 * m0  # the blob left through the +x face
    assert seq.mass_m3(10.0) - m0 == pytest.approx(seq.inflow_m3(10.0), rel=1e-9)


# -- motion ----------------------------------------------------------------------------------------
def test_translated_blob_moves_by_wind_times_dt():
    f = _blob(centre=(-8.0, 3.0, 5.0), width_m=1.8)
    wind, t = np.array([2.0, -0.8, 0.25]), 4.0
    g = advect(f, wind, t, boundary="periodic", scheme="conservative")
    mu0, _ = _moments(f, f)
    mu1, _ = _moments(g, f)
    vox = np.asarray(f.voxel_size_m)
    assert np.all(np.abs(mu1 - mu0 - wind * t) < 0.5 * vox)
    assert g.density.sum() == pytest.approx(f.density.sum(), rel=1e-6)
    # a (3, nz, ny, nx) and an (nz, ny, nx, 3) field of the same wind are the uniform wind
    a = advect(f, np.broadcast_to(wind[:, None, None, None], (3,) + f.shape), t, boundary="periodic",
               scheme="conservative")
    b = advect(f, np.broadcast_to(wind, f.shape + (3,)), t, boundary="periodic", scheme="conservative")
    np.testing.assert_array_equal(a.density, g.density)
    np.testing.assert_array_equal(b.density, g.density)


def test_rotation_turns_the_blob_and_keeps_a_constant_constant():
    f = _blob(centre=(10.0, 0.0, 6.0))
    omega, t = 0.1, np.pi / 2 / 0.1 / 2  # a quarter of a half turn: 45 degrees
    g = advect(f, _rotation(omega), t, boundary="closed")
    mu, _ = _moments(g, f)
    ang = np.arctan2(mu[1], mu[0])
    assert ang == pytest.approx(np.pi / 4, abs=0.08)
    # in a closed box the rotation must turn along the walls: its divergence-free projection
    c = FogField(FOG, np.full(SHAPE, 0.6, np.float32), LO, HI)
    w = divergence_free_wind(c, _rotation(omega), boundary="closed")
    assert np.abs(w.divergence_per_s(c.voxel_size_m)).max() < 1e-6
    h = advect(c, w, 3.0, 0.5, boundary="closed")
    np.testing.assert_allclose(h.density, 0.6, rtol=1e-5)


def test_diffusion_spreads_the_variance_by_2_d_t_per_axis():
    f = _blob(centre=(0.0, 0.0, 6.0), width_m=1.5)  # walls 4 sigma away: they do not hold it back
    D, t = 0.4, 2.0
    g = advect(f, (0.0, 0.0, 0.0), t, D, boundary="closed", scheme="conservative")
    _, v0 = _moments(f, f)
    _, v1 = _moments(g, f)
    np.testing.assert_allclose(v1 - v0, 2 * D * t, rtol=0.02)
    assert g.density.sum() == pytest.approx(f.density.sum(), rel=1e-6)


def test_positive_and_deterministic_with_substeps():
    f = _noise(3)
    tr = FogTransport(f, _rotation(0.3), diffusion_m2_per_s=2.0, boundary="clamp")
    assert tr.substeps(2.0) > 1  # a long step is cut into stable pieces
    a = tr.step(f, 2.0)
    b = FogTransport(f, _rotation(0.3), diffusion_m2_per_s=2.0, boundary="clamp").step(f, 2.0)
    assert a.density.tobytes() == b.density.tobytes()
    assert a.density.min() >= 0


# -- obstacles --------------------------------------------------------------------------------------
def _closed_box_mask() -> np.ndarray:
    m = np.zeros(SHAPE, bool)
    m[2:9, 8:16, 12:22] = True  # walls of a hollow building...
    m[3:8, 9:15, 13:21] = False  # ...with an empty inside
    return m


def test_fog_never_enters_a_closed_box_and_mass_is_conserved():
    solid = _closed_box_mask()
    inner = np.zeros(SHAPE, bool)
    inner[3:8, 9:15, 13:21] = True
    f = FogField(FOG, np.where(inner, 0.0, 1.0).astype(np.float32), LO, HI)
    for wind in [(3.0, 1.0, 0.5), _rotation(0.2)]:
        seq = FieldSequence(f, wind, diffusion_m2_per_s=1.0, solid=solid, boundary="closed", clock_s=0.5)
        m0 = seq.mass_m3(0.0)
        for t in (2.0, 6.0, 10.0):
            g = seq.at(t)
            assert np.all(g.density[solid] == 0) and np.all(g.density[inner] == 0)
        assert seq.mass_m3(10.0) == pytest.approx(m0, rel=1e-9)
    # no wind crosses an obstacle's face
    sw = face_winds(f, (3.0, 1.0, 0.5), solid=solid)
    u = sw.u_m_per_s
    touch = np.zeros(u.shape, bool)
    touch[..., :-1] |= solid
    touch[..., 1:] |= solid
    assert np.all(u[touch] == 0) and np.all(u[~touch] == 3.0)


def test_obstacle_sequence_with_open_faces_and_divergence_free_wind():
    solid = np.zeros(SHAPE, bool)
    solid[0:5, 9:15, 14:18] = True  # a block on the ground in the middle of the street
    f = _noise(4)
    w = divergence_free_wind(f, (4.0, 0.0, 0.0), solid=solid, boundary="clamp")
    div = w.divergence_per_s(f.voxel_size_m)
    assert np.abs(div[~solid]).max() < 1e-5 * 4.0 / min(f.voxel_size_m)
    touch = np.zeros(w.u_m_per_s.shape, bool)
    touch[..., :-1] |= solid
    touch[..., 1:] |= solid
    assert np.all(w.u_m_per_s[touch] == 0)
    seq = FieldSequence(f, w, solid=solid, boundary="clamp", diffusion_m2_per_s=0.2, clock_s=0.5)
    m0 = seq.mass_m3(0.0)
    g = seq.at(5.0)
    assert np.all(g.density[solid] == 0)
    assert seq.mass_m3(5.0) - m0 == pytest.approx(seq.inflow_m3(5.0), rel=1e-9, abs=1e-9 * m0)
    # a constant fog stays (nearly) constant in the projected wind: no pile-up against the block
    c = FogField(FOG, np.where(solid, 0.0, 1.0).astype(np.float32), LO, HI)
    h = FieldSequence(c, w, solid=solid, boundary="clamp", clock_s=0.5).at(5.0)
    assert np.abs(h.density[~solid] - 1.0).max() < 1e-4


def test_sequence_frames_do_not_depend_on_the_order_asked():
    f = _noise(5)
    kw = {"diffusion_m2_per_s": 0.3, "boundary": "periodic", "clock_s": 0.5, "gust_m_per_s": 0.8}
    s1 = FieldSequence(f, _rotation(0.1), rng=np.random.default_rng(7), **kw)
    s2 = FieldSequence(f, _rotation(0.1), rng=np.random.default_rng(7), **kw)
    late = s2.at(3.25).density.tobytes()  # asked first, off the clock
    a = [s1.at(t).density.tobytes() for t in (0.0, 1.0, 3.25)]
    assert s2.at(1.0).density.tobytes() == a[1] and late == a[2]
    assert s1.at(0.0).density.tobytes() == np.asarray(f.density).tobytes()
    s3 = FieldSequence(f, _rotation(0.1), rng=np.random.default_rng(8), **kw)
    assert s3.at(3.25).density.tobytes() != a[2]  # another seed, other gusts


# -- physics helpers and input checks ----------------------------------------------------------------
def test_stokes_settling_and_number():
    v = stokes_settling_velocity_m_per_s([5e-6, 10e-6, 20e-6])
    # v = 2 r^2 (rho_w - rho_a) g / (9 mu), by hand for r = 10 um
    assert v[1] == pytest.approx(2 * 1e-10 * (999.7 - 1.247) * 9.80665 / (9 * 1.76e-5), rel=1e-12)
    assert 0.008 < v[1] < 0.015 and v[2] / v[0] == pytest.approx(16.0)
    assert stokes_number(10e-6, 5.0, 1.0) < 0.01
    # settling moves a blob down by v t (a closed box, well away from the ground)
    f = _blob(centre=(0.0, 0.0, 7.0))
    g = advect(f, (0.0, 0.0, 0.0), 100.0, settling_m_per_s=0.02, boundary="closed")
    assert _moments(g, f)[0][2] - _moments(f, f)[0][2] == pytest.approx(-2.0, abs=0.5)
    with pytest.raises(FogsimInputError, match="radius_m"):
        stokes_settling_velocity_m_per_s(-1.0)


def test_bad_inputs_are_one_line_errors():
    f = _noise(6)
    with pytest.raises(FogsimInputError, match="wind_m_per_s"):
        advect(f, np.zeros((2, 3)), 1.0, scheme="conservative")
    with pytest.raises(FogsimInputError, match="solid"):
        advect(f, (1.0, 0, 0), 1.0, solid=np.zeros((2, 2, 2), bool))
    with pytest.raises(FogsimInputError, match="boundary"):
        advect(f, (1.0, 0, 0), 1.0, boundary="open", scheme="conservative")
    with pytest.raises(FogsimInputError, match="scheme"):
        advect(f, (1.0, 0, 0), 1.0, scheme="spectral")
    with pytest.raises(FogsimInputError, match="callable"):
        advect(f, lambda x, y: (x, y), 1.0)
    with pytest.raises(FogsimInputError, match="StaggeredWind"):
        StaggeredWind(np.zeros((2, 2, 3)), np.zeros((2, 3, 2)), np.zeros((2, 2, 2)))
    with pytest.raises(FogsimInputError, match="settling"):
        advect(f, (1.0, 0, 0), 1.0, settling_m_per_s=-0.1)
    with pytest.raises(FogsimInputError, match="not uniform"):
        FieldSequence(f, _rotation(), boundary="closed").displacement_m(1.0)
