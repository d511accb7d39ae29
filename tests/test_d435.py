"""The D435 sensor model: each source changes what it should and nothing else; switches; determinism.

Depth (lt_env.sensors.d435): correlated disparity noise, incidence angle, disparity quantisation, holes at
discontinuities and on low-IR-return materials. Colour (lt_env.sensors.colour_sensor, motion_blur):
shot and read noise at the auto-exposure's gain, blur by the camera's motion in the exposure.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numba as nb
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from support import SMALL, rollout_digest

from lt_env.config import CameraConfig, ColourConfig, ConfigError, DepthNoiseConfig
from lt_env.scenario import ScenarioError, load_scenario
from lt_env.sensors.blur_kernels import BLUR_FLOW_TOLERANCE, blur_pad, division_magic, motion_blur
from lt_env.sensors.colour_sensor import auto_exposure, colour_noise, noise_by_level, noise_table
from lt_env.sensors.d435 import StereoDepthNoise, axial_equivalent, depth_noise_for
from lt_env.sensors.depth_noise import D435DepthNoise, depth_edges
from lt_env.sensors.kernels import positive_min
from lt_env.sensors.motion_blur import blur, exposure_motion, moves
from lt_env.world.materials import LOW_IR_RETURN
from lt_env.world.spec import world_spec

K = np.array(CameraConfig().K)
W, H = 640, 480
OFF = {"correlation_window": 0.0, "disparity_step": 0.0, "incidence_coeff": 0.0, "low_return_dropout": 0.0}


def _noise(**kw) -> StereoDepthNoise:
    return StereoDepthNoise(DepthNoiseConfig(**kw), K, (W, H))


def _half_lag(err: np.ndarray, valid: np.ndarray) -> tuple[float, float]:
    """Lag (px) where the autocorrelation of ``err`` along rows falls to 1/2, and its value at lag 1."""
    e = np.where(valid, err - err[valid].mean(), 0.0)
    var = float((e[valid] ** 2).mean())
    rho = []
    for lag in range(64):
        m = valid[:, : e.shape[1] - lag] & valid[:, lag:]
        rho.append(float((e[:, : e.shape[1] - lag][m] * e[:, lag:][m]).mean()) / var)
        if rho[-1] < 0.5:
            break
    k = len(rho) - 1
    return k - 1 + (rho[k - 1] - 0.5) / (rho[k - 1] - rho[k]), rho[1]


def _wall(z: float, h: int = H, w: int = W) -> np.ndarray:
    return np.full((h, w), z, dtype=np.float32)


# --- depth: size, correlation, incidence, quantisation --------------------------------------------------------


@pytest.mark.parametrize("z", [1.0, 2.5])
def test_frontal_sigma_is_intels_formula(z):
    n = _noise(edge_dropout=0.0)
    rng = np.random.default_rng(3)
    err = np.concatenate([(n.apply(_wall(z), rng) - z).ravel() for _ in range(6)]).astype(np.float64)
    assert err.std() == pytest.approx(n.sigma(z), rel=0.06)
    assert n.sigma(z) == pytest.approx(z * z * 0.1 / (320.0 / np.tan(np.radians(43.5)) * 0.05))
    # disparity-domain noise reads slightly far (E[fB / (d + e)] > fB / d): z (sigma_d / d)^2, a few mm at most here
    assert abs(err.mean() - z * (n.sigma_d * z / n.fb) ** 2) < 4 * err.std() / np.sqrt(err.size / 300)


@pytest.mark.parametrize("window", [9.0, 5.0])
@pytest.mark.parametrize("size", [(640, 480), (320, 240)])
def test_correlation_length_on_a_flat_wall_is_the_configured_window(window, size):
    """The error's autocorrelation falls to 1/2 at half the window (a box's triangle), in stereo pixels."""
    w, h = size
    Ks = K * np.array([[w / W], [h / H], [1.0]])
    n = StereoDepthNoise(DepthNoiseConfig(edge_dropout=0.0, correlation_window=window), Ks, size)
    out = n.apply(_wall(2.0, h, w), np.random.default_rng(1))
    lag, _ = _half_lag(out.astype(np.float64) - 2.0, out > 0)
    measured = 2.0 * lag * n.fx / Ks[0, 0]  # stereo px
    assert measured == pytest.approx(window, rel=0.20)


def test_correlation_off_is_white_and_leaves_sigma():
    n = _noise(edge_dropout=0.0, correlation_window=0.0)
    out = n.apply(_wall(2.0), np.random.default_rng(2))
    err = out.astype(np.float64) - 2.0
    _, rho1 = _half_lag(err, out > 0)
    assert abs(rho1) < 0.05
    assert err.std() == pytest.approx(n.sigma(2.0), rel=0.05)
    corr = _noise(edge_dropout=0.0).apply(_wall(2.0), np.random.default_rng(2)) - 2.0
    assert _half_lag(corr.astype(np.float64), corr > -1)[1] > 0.9  # the default: neighbours share their error


def _tilted(theta_deg: float, z0: float = 1.5) -> np.ndarray:
    """A plane through (0, 0, z0) turned ``theta_deg`` about the camera's y axis."""
    x = (np.arange(W) - K[0, 2]) / K[0, 0]
    z = z0 / (1.0 - x * np.tan(np.radians(theta_deg)))
    return np.repeat(z[None, :], H, axis=0).astype(np.float32)


@pytest.mark.parametrize("theta", [60.0, 75.0])
def test_incidence_angle_grows_sigma_as_configured(theta):
    z = _tilted(theta)
    centre = (slice(H // 2 - 60, H // 2 + 60), slice(W // 2 - 30, W // 2 + 30))
    ratios = {}
    for coeff in (0.053, 0.0):
        n = _noise(edge_dropout=0.0, incidence_coeff=coeff)
        rng = np.random.default_rng(4)
        e = np.concatenate([((n.apply(z, rng) - z) / z**2)[centre].ravel() for _ in range(8)])
        ratios[coeff] = e.std() / n.k
    assert ratios[0.053] == pytest.approx(_noise().incidence_factor(1.5, theta), rel=0.10)
    assert ratios[0.0] == pytest.approx(1.0, rel=0.08)
    assert ratios[0.053] > 1.08 * ratios[0.0]


def test_disparity_quantisation_makes_depth_planes():
    n = _noise(edge_dropout=0.0, subpixel=1e-4, depth_unit=0.0)
    z = np.linspace(3.0, 3.3, W, dtype=np.float32)[None, :].repeat(H, axis=0)
    d = n.fb / n.apply(z, np.random.default_rng(0)).astype(np.float64)
    steps = d / (1.0 / 32.0)
    np.testing.assert_allclose(steps, np.rint(steps), atol=1e-3)
    assert len(np.unique(np.rint(steps))) < 20  # 0.3 m at 3 m spans ~16 steps of 1/32 px
    off = _noise(edge_dropout=0.0, subpixel=1e-4, depth_unit=0.0, disparity_step=0.0)
    np.testing.assert_allclose(off.apply(z, np.random.default_rng(0)), z, atol=5 * off.sigma(3.3))  # no steps


# --- depth: holes --------------------------------------------------------------------------------------------


def test_low_return_holes_only_on_marked_pixels():
    low = np.zeros((H, W), dtype=bool)
    low[:, : W // 3] = True
    for p in (0.9, 0.0):
        n = _noise(edge_dropout=0.5, low_return_dropout=p)
        out = n.apply(_wall(2.0), np.random.default_rng(7), low_return=low)
        assert np.all(out[~low] > 0)  # a flat wall has no edge: no other hole
        assert (out[low] == 0).mean() == pytest.approx(p, abs=0.01)
    unmarked = _noise().apply(_wall(2.0), np.random.default_rng(7))
    assert np.all(unmarked > 0)


def test_edge_holes_only_at_discontinuities():
    z = _wall(3.0)
    z[:, W // 2:] = 1.5
    z[100:140, 100:160] = 0.0  # nothing rendered there: no hole is made next to it
    n = _noise(edge_dropout=0.5)
    out = n.apply(z, np.random.default_rng(5))
    edges = depth_edges(z, 0.05)
    holes = (out == 0) & (z > 0)
    assert not np.any(holes & ~edges)
    assert holes[edges].mean() == pytest.approx(0.5, abs=0.08)
    assert np.all(out[z == 0] == 0)


def test_range_limits_and_zero_stay_zero():
    z = _wall(9.95)
    out = _noise(edge_dropout=0.0).apply(z, np.random.default_rng(0), valid_range=(0.2, 10.0))
    assert np.all((out == 0) | ((out >= 0.2) & (out <= 10.0)))
    assert 0.2 < (out == 0).mean() < 0.8  # sigma at 10 m is ~0.6 m: readings beyond 10 m read invalid
    assert np.all(_noise().apply(_wall(0.0), np.random.default_rng(0)) == 0)


# --- depth: switches, presets, validation --------------------------------------------------------------------


def test_all_stereo_sources_off_is_the_axial_model_bit_for_bit():
    cam = CameraConfig(noise=DepthNoiseConfig(**OFF))
    assert axial_equivalent(cam.noise)
    model = depth_noise_for(cam, K)
    assert type(model) is D435DepthNoise
    z = np.random.default_rng(0).uniform(0.5, 6.0, (H, W)).astype(np.float32)
    axial = depth_noise_for(CameraConfig(model="axial"), K)
    a = model.apply(z, np.random.default_rng(9), (0.2, 10.0))
    b = axial.apply(z, np.random.default_rng(9), (0.2, 10.0))
    assert np.array_equal(a, b)
    assert type(depth_noise_for(CameraConfig(), K)) is StereoDepthNoise


@pytest.mark.slow
def test_depth_noise_off_gives_the_rendered_depth_exactly():
    env = gym.make("LTWarehouse-v0", depth_noise=False, cameras=["top"], **SMALL).unwrapped
    try:
        obs, _ = env.reset(seed=0)
        obs, *_ = env.step(np.array([0.5, 0.0, 0.4], dtype=np.float32))
        ch = env.chains["top"]
        _, clean, _ = ch.camera.render(ch.last.T_world_optical, ch.conditions.light, False)
        assert np.array_equal(obs["depth_top"], clean)
    finally:
        env.close()


def test_stereo_model_validates_its_keys():
    with pytest.raises(ConfigError, match="camera.model"):
        gym.make("LTWarehouse-v0", sensor_model="kinect")
    with pytest.raises(ConfigError, match="camera.noise.low_return_dropout"):
        gym.make("LTWarehouse-v0", camera={"noise": {"low_return_dropout": 1.5}})
    with pytest.raises(ConfigError, match="camera.noise.correlation_window"):
        gym.make("LTWarehouse-v0", camera={"noise": {"correlation_window": -1.0}})
    with pytest.raises(ConfigError, match="camera.colour.max_gain"):
        gym.make("LTWarehouse-v0", camera={"colour": {"max_gain": 0.5}})
    with pytest.raises(ValueError, match="DepthNoiseConfig.incidence_coeff"):
        StereoDepthNoise(DepthNoiseConfig(incidence_coeff=float("nan")), K, (W, H))
    with pytest.raises(ValueError, match="depth"):
        _noise().apply(_wall(1.0, 10, 10), np.random.default_rng(0))
    with pytest.raises(ValueError, match="low_return"):
        _noise().apply(_wall(1.0), np.random.default_rng(0), low_return=np.zeros((H, W), np.uint8))


# --- low-IR-return materials in the world --------------------------------------------------------------------


def test_black_parts_are_low_return_and_scenarios_can_mark_categories(tmp_path):
    from lt_env.world.models import forklift_parts

    low = [q for q in forklift_parts() if q.material in LOW_IR_RETURN]
    assert {q.material for q in low} == {"black_paint", "black_rubber"} and len(low) == 7  # carriage, forks, wheels
    text = Path(load_scenario("small").path).read_text()
    marked = tmp_path / "marked.yaml"
    marked.write_text(text + "\nmaterials:\n  - {category: trash_bin, material: black_plastic}\n")
    spec = world_spec(load_scenario(marked))
    bins = [o for o in spec.objects if o.category == "trash_bin"]
    assert bins and all(q.material == "black_plastic" for o in bins for q in o.parts)
    for bad, key in (("{category: bins, material: black_plastic}", "materials[0].category"),
                     ("{category: trash_bin, material: velvet}", "materials[0].material")):
        p = tmp_path / "bad.yaml"
        p.write_text(text + f"\nmaterials:\n  - {bad}\n")
        with pytest.raises(ScenarioError, match=key.replace("[", r"\[").replace("]", r"\]")):
            world_spec(load_scenario(p))


@pytest.mark.slow
def test_env_holes_on_the_forklifts_black_parts_and_nowhere_unexplained():
    """In view of the forklift: ~90 % of its black parts' pixels read invalid; every hole has its cause."""
    env = gym.make("LTWarehouse-v0", width=160, height=120).unwrapped
    try:
        obs, _ = env.reset(seed=0, options={"robot_pose": (10.0, 5.5, 0.0)})
        for name, ch in env.chains.items():
            low = ch._low_return_mask(ch.last.T_world_optical)
            assert low is not None and low.sum() > 500
            _, clean, _ = ch.camera.render(ch.last.T_world_optical, ch.conditions.light, False)
            depth = obs[f"depth_{name}"]
            assert (depth[low] == 0).mean() == pytest.approx(0.9, abs=0.05)
            holes = (depth == 0) & (clean > 0)
            explained = low | depth_edges(clean, 0.05) | (clean > 8.0)  # far pixels may fall out of range
            assert not np.any(holes & ~explained), name
    finally:
        env.close()


# --- colour: exposure, shot and read noise -------------------------------------------------------------------


def test_auto_exposure_lengthens_then_gains():
    cfg = ColourConfig()
    day, dusk, dark = (auto_exposure(level, cfg) for level in (1.0, 0.5, 0.2))
    assert (day.time, day.gain) == (pytest.approx(0.0156), 1.0)
    assert dusk.time == pytest.approx(0.0312) and dusk.gain == 1.0
    assert dark.time == pytest.approx(0.0333) and dark.gain == pytest.approx(15.6 / 0.2 / 33.3)
    assert auto_exposure(1e-6, cfg).gain == cfg.max_gain
    with pytest.raises(ValueError, match="light_level"):
        auto_exposure(0.0, cfg)


@pytest.mark.parametrize("level", [1.0, 0.2])
def test_colour_noise_follows_photon_transfer(level):
    cfg = ColourConfig()
    exp = auto_exposure(level, cfg)
    table = noise_table(noise_by_level(cfg, exp, 0.0))
    rng = np.random.default_rng(0)
    for v in (20, 128, 230):
        img = np.full((240, 320, 3), v, dtype=np.uint8)
        out = colour_noise(img, table, rng).astype(np.float64)
        k = exp.gain * 255.0 / cfg.full_well
        expect = np.sqrt(k * v + (k * cfg.read_noise) ** 2 + 1.0 / 12.0)  # + the rounding to whole levels
        assert out.std() == pytest.approx(expect, rel=0.06)
        assert abs(out.mean() - v) < 0.02


def test_colour_noise_reads_a_strided_image_as_its_copy():
    """A render's RGB view of its RGBA buffer gets the values its contiguous copy would (the same draw too)."""
    table = noise_table(noise_by_level(ColourConfig(), auto_exposure(1.0, ColourConfig()), 0.0))
    rgba = np.random.default_rng(3).integers(0, 256, (37, 53, 4), dtype=np.uint8)
    view = rgba[:, :, :3]
    got = colour_noise(view, table, np.random.default_rng(5))
    assert got.flags.c_contiguous and got.shape == view.shape
    assert np.array_equal(got, colour_noise(np.ascontiguousarray(view), table, np.random.default_rng(5)))
    flat = np.ascontiguousarray(view).reshape(-1)
    assert np.array_equal(got.reshape(-1), colour_noise(flat, table, np.random.default_rng(5)))


def test_colour_noise_adds_the_ageing_noise_and_its_switch():
    cfg = ColourConfig()
    exp = auto_exposure(1.0, cfg)
    s0, s6 = noise_by_level(cfg, exp, 0.0), noise_by_level(cfg, exp, 6.0)
    np.testing.assert_allclose(s6**2, s0**2 + 36.0, rtol=1e-5)
    envs = {}
    for shot in (True, False):
        env = gym.make("LTWarehouse-v0", cameras=["top"], camera={"colour": {"shot_noise": shot}}, **SMALL).unwrapped
        envs[shot] = env
    clean = gym.make("LTWarehouse-v0", cameras=["top"], sensor_model="axial", **SMALL).unwrapped
    try:
        frames = {k: e.reset(seed=0)[0]["rgb_top"] for k, e in envs.items()}
        ref = clean.reset(seed=0)[0]["rgb_top"]
        assert np.array_equal(frames[False], ref)  # off: no noise in a session without ageing, as the axial model
        assert 0.5 < np.abs(frames[True].astype(int) - ref).mean() < 3.0
        chain = envs[True].chains["top"]
        aged = dataclasses.replace(chain.conditions, rgb_noise_std=6.0)
        chain.configure(aged)
        assert chain.colour_noise[128] == pytest.approx(np.sqrt(s0[128] ** 2 + 36.0))
    finally:
        for e in (*envs.values(), clean):
            e.close()


def test_colour_noise_off_with_ageing_is_the_axial_models_gaussian_noise():
    kw = {"cameras": ["top"], **SMALL}
    envs = [gym.make("LTWarehouse-v0", camera={"colour": {"shot_noise": False}}, **kw).unwrapped,
            gym.make("LTWarehouse-v0", sensor_model="axial", **kw).unwrapped]
    try:
        frames = []
        for env in envs:
            env.reset(seed=0)
            ch = env.chains["top"]
            ch.configure(dataclasses.replace(ch.conditions, rgb_noise_std=4.0))
            frames.append(env.step(np.zeros(3, dtype=np.float32))[0]["rgb_top"])
        assert envs[0].chains["top"].colour_noise is None
        assert np.array_equal(frames[0], frames[1])
        ch = envs[1].chains["top"]
        clean = ch.camera.render(ch.last.T_world_optical, ch.conditions.light, False)[0]
        assert (frames[1].astype(float) - clean).std() == pytest.approx(4.0, rel=0.15)
    finally:
        for env in envs:
            env.close()


# --- colour: motion blur -------------------------------------------------------------------------------------


def _exact_flow(intr, R, t, depth, far, cap):
    """Each pixel's own image motion (du, dv) in the exposure, float32 as the kernel rounds it."""
    h, w = depth.shape
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    xt, yt = (jj - intr[2]) / intr[0], (ii - intr[3]) / intr[1]
    z = np.where(depth > 0, depth.astype(np.float64), far)
    s = np.einsum("ab,bhw->ahw", R, np.stack([xt, yt, np.ones_like(xt)])) * z + t[:, None, None]
    front = s[2] > 1e-6
    du = np.where(front, intr[0] * s[0] / np.where(front, s[2], 1.0) - intr[0] * xt, 0.0)
    dv = np.where(front, intr[1] * s[1] / np.where(front, s[2], 1.0) - intr[1] * yt, 0.0)
    n = np.hypot(du, dv)
    f = np.where(n > cap, cap / np.maximum(n, 1e-300), 1.0)
    return (du * f).astype(np.float32), (dv * f).astype(np.float32)


def _as_render_view(rgb):
    """``rgb`` in a render's layout: the RGB view of an RGBA buffer (the layout the env's frames have)."""
    if not rgb.flags.c_contiguous:
        return rgb
    rgba = np.zeros(rgb.shape[:2] + (4,), np.uint8)
    rgba[:, :, :3] = rgb
    return rgba[:, :, :3]


def _blurred_with_flow(rgb, depth, intr, R, t, cap, prefix_fill=None, contiguous=False):
    """The kernel's output and the flow it blurred each pixel with; ``rgb`` is given in a render's layout unless
    ``contiguous``."""
    rgb = np.ascontiguousarray(rgb) if contiguous else _as_render_view(rgb)
    h, w = depth.shape
    prefix = np.empty((h, w + 1 + 2 * blur_pad(cap)), np.uint64)
    if prefix_fill is not None:
        prefix[:] = prefix_fill
    flow = np.full((h, w, 2), np.nan, np.float32)
    out = motion_blur(rgb, depth, intr, R, t, 10.0, cap, prefix, flow)
    return out, flow[..., 0], flow[..., 1]


def _assert_flow_is_faithful(du, dv, exact_du, exact_dv):
    """Every pixel's flow within BLUR_FLOW_TOLERANCE px of its own; returns the fraction of pixels that took
    their tile's shared flow rather than their own."""
    err = np.hypot(du.astype(np.float64) - exact_du, dv.astype(np.float64) - exact_dv)
    assert err.max() <= BLUR_FLOW_TOLERANCE + 1e-6, err.max()
    return float(np.mean(err > 0))


def _scene_depth(rng, h, w):
    """A floor-like ramp, a near box (a depth step the translation resolves) and a hole of no return."""
    depth = np.linspace(1.0, 6.0, h, dtype=np.float32)[:, None].repeat(w, axis=1)
    depth[h // 4: h // 2, w // 3: w // 2] = 0.4
    depth[3 * h // 4:, : w // 5] = 0.0
    depth[rng.random((h, w)) < 0.002] = 0.0
    return depth


@nb.njit
def _segment_of(a, b):
    """A pixel's segment from its flow (a, b): along columns or rows, its main and cross extent, its sample
    count - 1 and the main direction's sign."""
    hor = abs(a) >= abs(b)
    md, cd = (a, b) if hor else (b, a)
    return hor, md, cd, int(np.rint(abs(md))), 1 if md > 0 else -1


@nb.njit
def _blur_by_samples(rgb, du, dv):
    """The blur's definition, one sample per pixel step along the motion (the kernel sums runs instead)."""
    h, w, nc = rgb.shape
    out = np.empty_like(rgb)
    for i in range(h):
        for j in range(w):
            hor, md, cd, m, sign = _segment_of(du[i, j], dv[i, j])
            tot = np.zeros(nc)
            cnt = 0
            for k in range(m + 1):
                main = (j if hor else i) - sign * k
                cr = (i if hor else j) + int(np.floor(0.5 - k * cd / max(m, 1)))  # the nearest line, halves up
                cr = min(max(cr, 0), (h if hor else w) - 1)
                if 0 <= main < (w if hor else h):
                    ii, jj = (cr, main) if hor else (main, cr)
                    for c in range(nc):
                        tot[c] += rgb[ii, jj, c]
                    cnt += 1
            for c in range(nc):
                out[i, j, c] = (int(tot[c]) + cnt // 2) // cnt
    return out


@pytest.mark.slow
def test_motion_blur_is_the_mean_along_each_pixels_motion():
    rng = np.random.default_rng(1)
    h, w = 60, 80
    intr = np.array([75.0, 75.0, 40.3, 30.1])
    shared = []
    for k in range(6):
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        if k % 2:
            depth = rng.uniform(0.5, 6.0, (h, w)).astype(np.float32)
            depth[rng.random((h, w)) < 0.1] = 0.0
        else:
            depth = _scene_depth(rng, h, w)
        R = Rotation.from_rotvec(rng.normal(0, 0.05 if k % 2 else 0.01, 3)).as_matrix()
        t = rng.normal(0, 0.05, 3) if k % 2 else rng.normal(0, 0.002, 3)
        got, du, dv = _blurred_with_flow(rgb, depth, intr, R, t, 64.0)
        shared.append(_assert_flow_is_faithful(du, dv, *_exact_flow(intr, R, t, depth, 10.0, 64.0)))
        assert np.array_equal(got, _blur_by_samples(rgb, du, dv))
    assert max(shared) > 0.3 and min(shared) < 0.05  # both kinds of tile are exercised


@nb.njit
def _blur_by_runs(rgb, du, dv):
    """The blur summed pixel by pixel, run by run (each stretch of the segment on one row or column), with the
    run ends from the same float64 operations as the kernel's: the kernel must equal it bit for bit."""
    h, w, nc = rgb.shape
    out = np.empty_like(rgb)
    for i in range(h):
        for j in range(w):
            hor, md, cd, m, sign = _segment_of(du[i, j], dv[i, j])
            main0, cross0 = (j, i) if hor else (i, j)
            n_main, n_cross = (w, h) if hor else (h, w)
            slope = cd / max(m, 1)
            last = int(np.floor(0.5 - m * slope))  # the last sample's line, relative to the pixel's
            step = -1 if last < 0 else 1
            tot = np.zeros(nc, dtype=np.int64)
            cnt, k0, rel = 0, 0, 0
            while True:
                if rel == last:
                    k1 = m
                else:
                    edge = rel if step < 0 else rel + 1
                    k1 = min(int(np.floor((0.5 - edge) / slope)), m)
                    if step > 0 and 0.5 - k1 * slope == edge:
                        k1 -= 1
                    k1 = max(k1, k0 - 1)
                for k in range(k0, k1 + 1):
                    p = main0 - sign * k
                    if 0 <= p < n_main:
                        cl = min(max(cross0 + rel, 0), n_cross - 1)
                        ii, jj = (cl, p) if hor else (p, cl)
                        for c in range(nc):
                            tot[c] += rgb[ii, jj, c]
                        cnt += 1
                if rel == last:
                    break
                k0 = k1 + 1
                rel += step
            for c in range(nc):
                out[i, j, c] = (tot[c] + cnt // 2) // cnt
    return out


def test_motion_blur_kernel_equals_the_run_by_run_sum_on_any_motion_and_layout():
    """Mostly horizontal and mostly vertical motions, long ones (up to the cap), a strided view as input, tiles
    that share a flow and tiles that take each pixel's own; the flow used is each pixel's within the
    tolerance."""
    rng = np.random.default_rng(7)
    h, w = 48, 64
    intr = np.array([60.0, 61.0, 31.7, 23.2])
    shared = []
    for k in range(12):
        rgba = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
        rgb = rgba[:, :, :3]  # as a render's: a view of its RGBA buffer
        if k % 2:
            depth = rng.uniform(0.2, 6.0, (h, w)).astype(np.float32)
            depth[rng.random((h, w)) < 0.1] = 0.0
        else:
            depth = _scene_depth(rng, h, w)
        R = Rotation.from_rotvec(rng.normal(0, (0.02, 0.1, 0.4)[k % 3], 3)).as_matrix()
        t = rng.normal(0, 0.1, 3) if k % 4 else np.zeros(3)
        cap = (64.0, 8.0, 200.0)[k % 3]
        exact_du, exact_dv = _exact_flow(intr, R, t, depth, 10.0, cap)
        assert (np.abs(exact_dv) > np.abs(exact_du)).any() or k % 3 == 0
        got, du, dv = _blurred_with_flow(rgb, depth, intr, R, t, cap)
        shared.append(_assert_flow_is_faithful(du, dv, exact_du, exact_dv))
        assert np.array_equal(got, _blur_by_runs(np.ascontiguousarray(rgb), du, dv))
        again, _, _ = _blurred_with_flow(rgb, depth, intr, R, t, cap, prefix_fill=7)
        assert np.array_equal(got, again)  # the scratch's old contents do not matter
    assert max(shared) > 0.3 and min(shared) < 0.05  # both kinds of tile are exercised


@pytest.mark.slow  # compiles the kernel a second time, for contiguous arrays
def test_motion_blur_of_a_contiguous_image_equals_that_of_a_view():
    rng = np.random.default_rng(8)
    h, w = 48, 64
    intr = np.array([60.0, 61.0, 31.7, 23.2])
    for k in range(4):
        rgb = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)[:, :, :3]
        depth = _scene_depth(rng, h, w)
        R = Rotation.from_rotvec(rng.normal(0, (0.02, 0.1, 0.4)[k % 3], 3)).as_matrix()
        t = rng.normal(0, 0.1, 3)
        view, _, _ = _blurred_with_flow(rgb, depth, intr, R, t, 64.0)
        dense, _, _ = _blurred_with_flow(rgb, depth, intr, R, t, 64.0, prefix_fill=7, contiguous=True)
        assert np.array_equal(view, dense)


def test_motion_blur_shares_a_flow_only_where_it_is_smooth():
    """A yaw with the camera off the turning axis: the far wall's tiles share their flow; a near box's edge,
    whose translation parallax differs from the wall's by more than the tolerance, takes each pixel's own."""
    h, w = 96, 128
    intr = np.array([110.0, 110.0, 63.5, 47.5])
    depth = np.full((h, w), 6.0, np.float32)
    depth[:, 60:] = 0.5
    R = Rotation.from_rotvec([0.0, 0.02, 0.0]).as_matrix()
    t = np.array([0.01, 0.0, 0.0])
    rgb = np.random.default_rng(3).integers(0, 256, (h, w, 3), dtype=np.uint8)
    exact_du, exact_dv = _exact_flow(intr, R, t, depth, 10.0, 64.0)
    got, du, dv = _blurred_with_flow(rgb, depth, intr, R, t, 64.0)
    _assert_flow_is_faithful(du, dv, exact_du, exact_dv)
    assert np.array_equal(du[:, 56:64], exact_du[:, 56:64])  # the step's tiles: each pixel its own flow
    assert np.mean(du[:, :48] != exact_du[:, :48]) > 0.5  # the wall: shared
    assert np.array_equal(got, _blur_by_runs(rgb, du, dv))


def test_blur_means_by_multiplication_are_exact_divisions():
    """(x + n // 2) * ceil(2^32 / n) >> 32 == (x + n // 2) // n for every sum x of n pixels, n up to the cap."""
    magic = division_magic(4001).astype(object)
    for n in range(1, 4002):
        x = np.arange(255 * n + 1, dtype=object) if n <= 130 else np.array([0, 255 * n - 1, 255 * n], dtype=object)
        x = x + n // 2
        assert np.array_equal((x * magic[n]) >> 32, x // n), n


def test_positive_min_is_the_nearest_return():
    d = np.array([[0.0, 3.5, np.inf], [0.7, 0.0, 2.0]], dtype=np.float32)
    assert positive_min(d, 10.0) == np.float64(np.float32(0.7))
    assert positive_min(np.zeros((2, 2), np.float32), 10.0) == 10.0
    assert positive_min(np.full((1, 2), np.inf, np.float32), 10.0) == np.inf


def test_motion_blur_length_is_focal_length_times_turn_in_the_exposure():
    """A vertical edge smears over f * omega * t_exp px when the camera yaws; no motion, no blur."""
    h, w = 40, 200
    Ks = np.array([[300.0, 0, 100.0], [0, 300.0, 20.0], [0, 0, 1]])
    rgb = np.zeros((h, w, 3), dtype=np.uint8)
    rgb[:, 100:] = 200
    depth = np.full((h, w), 3.0, dtype=np.float32)
    omega, dt, t_exp = 1.5, 1.0 / 30.0, 0.0156  # rad/s (86 deg/s), frame period, exposure
    T0 = np.eye(4)
    T1 = np.eye(4)
    T1[:3, :3] = Rotation.from_rotvec([0.0, omega * dt, 0.0]).as_matrix()  # yaw about the optical y axis
    R, t = exposure_motion(T0, T1, t_exp / dt)
    assert moves(R, t, Ks, (w, h), depth, 10.0)
    out = blur(_as_render_view(rgb), depth, Ks, R, t, 10.0)
    ramp = np.flatnonzero((out[h // 2, :, 0] > 5) & (out[h // 2, :, 0] < 195))
    assert len(ramp) + 1 == pytest.approx(300.0 * omega * t_exp, abs=1.5)
    assert not moves(np.eye(3), np.zeros(3), Ks, (w, h), depth, 10.0)
    assert np.array_equal(blur(_as_render_view(rgb), depth, Ks, np.eye(3), np.zeros(3), 10.0), rgb)


@pytest.mark.slow
def test_env_blurs_while_turning_only_and_blur_has_a_switch():
    def frames(blur_on: bool, action) -> np.ndarray:
        env = gym.make("LTWarehouse-v0", cameras=["top"], width=160, height=120,
                       camera={"colour": {"motion_blur": blur_on, "shot_noise": False}}).unwrapped
        try:
            env.reset(seed=0)
            for _ in range(12):
                obs, *_ = env.step(np.asarray(action, dtype=np.float32))
            return obs["rgb_top"].astype(np.float64)
        finally:
            env.close()

    def sharpness(img):
        return np.abs(np.diff(img.mean(axis=2), axis=1)).mean()

    turning_blur, turning_sharp = frames(True, [0, 0, 1.0]), frames(False, [0, 0, 1.0])
    assert sharpness(turning_blur) < 0.8 * sharpness(turning_sharp)
    assert np.array_equal(frames(True, [0, 0, 0]), frames(False, [0, 0, 0]))


# --- determinism ---------------------------------------------------------------------------------------------

_ALL_ON = {"scenario": "warehouse", "width": 96, "height": 72, "camera": {"noise": {"scale": 1.3}}}


@pytest.mark.slow
def test_all_sources_on_bit_identical_across_processes():
    """A turning rollout in the default warehouse (blur, holes, correlated noise, colour noise) in two processes."""
    here = rollout_digest(2, 12, **_ALL_ON)
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from support import rollout_digest; "
            f"print(rollout_digest(2, 12, **{_ALL_ON!r}))")
    out = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)], capture_output=True, text=True,
                         check=True, timeout=300)
    assert out.stdout.strip().splitlines()[-1] == here
    assert rollout_digest(2, 12, **{**_ALL_ON, "sensor_model": "axial"}) != here


# --- each switch in the env: what it changes and what it leaves ----------------------------------------------

_FORKLIFT = (10.0, 5.5, 0.0)  # the forklift waits 3 m ahead: its wheels and forks are black
_TURN = np.array([0.0, 0.0, 0.6], dtype=np.float32)


def _turning_frames(noise: dict | None = None, colour: dict | None = None, steps: int = 8):
    """Top camera frames (160x120) of a turn starting before the forklift, with the low-IR and edge masks."""
    env = gym.make("LTWarehouse-v0", cameras=["top"], width=160, height=120,
                   camera={"noise": noise or {}, "colour": colour or {}}).unwrapped
    try:
        obs, _ = env.reset(seed=0, options={"robot_pose": _FORKLIFT})
        out = []
        for _ in range(steps):
            obs, r, term, trunc, info = env.step(_TURN)
            ch = env.chains["top"]
            _, clean, _ = ch.camera.render(ch.last.T_world_optical, ch.conditions.light, False)
            low = ch._low_return_mask(ch.last.T_world_optical)
            rest = {k: v for k, v in obs.items() if k not in ("rgb_top", "depth_top")}
            out.append({"rgb": obs["rgb_top"], "depth": obs["depth_top"], "clean": clean,
                        "low": np.zeros(clean.shape, bool) if low is None else low,
                        "edges": depth_edges(clean, ch.depth_noise.config.edge_threshold),
                        "rest": (rest, r, term, trunc, info)})
        return out
    finally:
        env.close()


@pytest.fixture(scope="module")
def default_frames():
    return _turning_frames()


def _same_rest(a, b):
    from support import digest

    assert digest(a["rest"]) == digest(b["rest"])  # poses, odometry, masks, reward, info: sensors touch none


@pytest.mark.parametrize("key, value", [("correlation_window", 0.0), ("incidence_coeff", 0.0),
                                        ("disparity_step", 0.0)])
def test_depth_error_switches_change_the_depth_values_only(default_frames, key, value):
    for on, off in zip(default_frames, _turning_frames(noise={key: value}), strict=True):
        assert np.array_equal(on["rgb"], off["rgb"])
        _same_rest(on, off)
        both = (on["depth"] > 0) & (off["depth"] > 0)
        assert not np.array_equal(on["depth"][both], off["depth"][both])
        # the holes' causes are not these sources: valid in one and not the other only past the range limits
        flips = (on["depth"] > 0) != (off["depth"] > 0)
        if key != "correlation_window":  # same draws: the same dropout coins
            assert not np.any(flips & (on["clean"] < 8.0))


def test_low_return_switch_changes_the_low_ir_pixels_only(default_frames):
    for on, off in zip(default_frames, _turning_frames(noise={"low_return_dropout": 0.0}), strict=True):
        low = on["low"]
        assert low.sum() > 100  # the black parts are in view
        assert np.array_equal(on["depth"][~low], off["depth"][~low])
        assert np.array_equal(on["rgb"], off["rgb"])
        _same_rest(on, off)
        assert (on["depth"][low] == 0).mean() > 0.8
        assert (off["depth"][low & ~on["edges"] & (on["clean"] < 8.0)] == 0).mean() < 0.02


def test_edge_switch_changes_the_discontinuities_only(default_frames):
    for on, off in zip(default_frames, _turning_frames(noise={"edge_dropout": 0.0}), strict=True):
        edges = on["edges"]
        assert np.array_equal(on["depth"][~edges], off["depth"][~edges])
        assert np.array_equal(on["rgb"], off["rgb"])
        _same_rest(on, off)
        rim = edges & ~on["low"] & (on["clean"] > 0) & (on["clean"] < 8.0)
        assert (on["depth"][rim] == 0).mean() == pytest.approx(0.5, abs=0.1)
        assert (off["depth"][rim] == 0).mean() < 0.02


@pytest.mark.parametrize("key", ["shot_noise", "motion_blur"])
def test_colour_switches_change_the_colour_only(default_frames, key):
    for k, (on, off) in enumerate(zip(default_frames, _turning_frames(colour={key: False}), strict=True)):
        assert np.array_equal(on["depth"], off["depth"])
        _same_rest(on, off)
        if key == "shot_noise" or k >= 4:  # the turn speeds up at 3 rad/s^2: a pixel's smear from the 5th frame on
            assert np.abs(on["rgb"].astype(int) - off["rgb"]).mean() > 0.3


def _all_acting_digest(seed: int) -> tuple[str, float]:
    """Digest of a turn before the forklift (its black parts in view: every source acts, sigma x 1.3) and the
    fraction of its low-IR pixels that read invalid."""
    from support import digest

    env = gym.make("LTWarehouse-v0", width=96, height=72, camera={"noise": {"scale": 1.3}}).unwrapped
    try:
        h = digest(env.reset(seed=seed, options={"robot_pose": _FORKLIFT}))
        holes = []
        for _ in range(6):
            obs, *rest = env.step(_TURN)
            h = digest([h, obs, rest])
            ch = env.chains["top"]
            low = ch._low_return_mask(ch.last.T_world_optical)
            if low is not None:
                holes.append(float((obs["depth_top"][low] == 0).mean()))
        return h, (min(holes) if len(holes) == 6 else 0.0)
    finally:
        env.close()


def test_all_sources_acting_bit_identical_across_processes():
    here, holes = _all_acting_digest(3)
    assert holes > 0.8  # the low-IR holes are part of what is compared
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from test_d435 import _all_acting_digest; "
            "print(_all_acting_digest(3)[0])")
    out = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)], capture_output=True, text=True,
                         check=True, timeout=300)
    assert out.stdout.strip().splitlines()[-1] == here
    assert _all_acting_digest(4)[0] != here
