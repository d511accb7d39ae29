"""Synthetic RGB-D shelf frames with ground-truth labels, for tests and benchmarks of the segmenters."""

from __future__ import annotations

import numpy as np

__all__ = ["D435_K", "render_boxes", "shelf_scene", "two_boxes_scene"]

D435_K = np.array([[615.256103515625, 0.0, 322.1002502441406],
                   [0.0, 615.34765625, 249.78524780273438],
                   [0.0, 0.0, 1.0]])


def render_boxes(boxes: np.ndarray, colours: np.ndarray, labels: np.ndarray, cam_pos: np.ndarray,
                 yaw: float, pitch: float, width: int = 640, height: int = 480,
                 k: np.ndarray = D435_K) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast axis-aligned boxes (M, 2, 3) (world z up) into an organised camera-frame cloud.

    Returns points (H*W, 3) in the optical frame (x right, y down, z forward; NaN where no hit),
    uint8 colours and the label of the box hit (-1 for none).
    """
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    d_cam = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u, float)], -1)
    d_cam = d_cam.reshape(-1, 3)
    # optical -> body (x fwd, y left, z up), then yaw/pitch to world
    opt2body = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    cp, sp, cy, sy = np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    r_pitch = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])  # positive pitch looks down
    r_yaw = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    r = r_yaw @ r_pitch @ opt2body
    d_w = d_cam @ r.T
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d_w
    best_t = np.full(d_w.shape[0], np.inf)
    best = np.full(d_w.shape[0], -1)
    for i, (lo, hi) in enumerate(boxes):
        with np.errstate(invalid="ignore"):
            t1 = (lo - cam_pos) * inv
            t2 = (hi - cam_pos) * inv
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (tmax >= tmin) & (tmin > 1e-6) & (tmin < best_t)
        best_t[hit] = tmin[hit]
        best[hit] = i
    ok = best >= 0
    pts = np.full((d_w.shape[0], 3), np.nan)
    pts[ok] = d_cam[ok] * best_t[ok, None]  # camera frame: t along the unnormalised ray, z = t
    cols = np.zeros((d_w.shape[0], 3), np.uint8)
    cols[ok] = colours[best[ok]]
    lab = np.where(ok, labels[np.maximum(best, 0)], -1)
    return pts, cols, lab


def shelf_scene(rng: np.random.Generator, distance: float = 2.2, noise: float = 0.002,
                colour_noise: float = 4.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 640x480 frame: floor, back wall, a grey rack with three shelves and coloured boxes on them.

    Ground-truth labels: 0 floor, 1 wall, 2 rack (uprights + shelf boards), 3.. one per box.
    """
    boxes = [np.array([[-2.0, -6.0, -0.05], [12.0, 6.0, 0.0]]),  # floor
             np.array([[distance + 1.2, -6.0, 0.0], [distance + 1.3, 6.0, 3.0]])]  # back wall
    colours = [np.array([150, 140, 120]), np.array([200, 200, 205])]
    labels = [0, 1]
    x0, x1 = distance, distance + 0.8
    rack = np.array([90, 95, 100])
    for y in (-1.6, -0.0, 1.6):  # uprights
        boxes.append(np.array([[x0, y - 0.04, 0.0], [x1, y + 0.04, 2.2]]))
        colours.append(rack)
        labels.append(2)
    palette = np.array([[205, 140, 70], [180, 60, 40], [60, 110, 170], [200, 180, 60], [70, 150, 80],
                        [140, 90, 160]])
    nxt = 3
    for z in (0.1, 0.8, 1.5):  # shelf boards
        boxes.append(np.array([[x0, -1.6, z], [x1, 1.6, z + 0.04]]))
        colours.append(rack)
        labels.append(2)
        y = -1.5
        while True:
            w = rng.uniform(0.3, 0.55)
            if y + w > 1.5:
                break
            if rng.random() < 0.8 and not (-0.1 < y + w / 2 < 0.1):
                h = rng.uniform(0.25, 0.5)
                d = rng.uniform(0.35, 0.6)
                lo = np.array([x0 + 0.05, y, z + 0.04])
                boxes.append(np.array([lo, lo + [d, w - 0.03, h]]))
                colours.append(palette[rng.integers(len(palette))])
                labels.append(nxt)
                nxt += 1
            y += w
    cam = np.array([0.0, 0.0, 1.1])
    pts, cols, lab = render_boxes(np.array(boxes), np.array(colours, np.uint8), np.array(labels), cam,
                                  yaw=0.0, pitch=0.12)
    ok = np.isfinite(pts[:, 0])
    pts[ok] += rng.normal(0.0, noise, size=(int(ok.sum()), 3)) * pts[ok, 2:3] / 2.0
    c = cols.astype(float) + rng.normal(0.0, colour_noise, size=cols.shape)
    cols = np.clip(c, 0, 255).astype(np.uint8)
    return pts, cols, lab


def two_boxes_scene(rng: np.random.Generator, gap: float = 0.5, size: float = 0.4,
                    spacing: float = 0.01) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two coloured boxes on a grey plane, sampled on a grid (camera 2 m above-front, z forward).

    Labels: 0 plane, 1 red box, 2 blue box.
    """
    parts, cols, labs = [], [], []
    g = np.arange(-1.0, 1.0, spacing)
    px, py = np.meshgrid(g, g)
    parts.append(np.stack([px.ravel(), py.ravel(), np.zeros(px.size)], 1))
    cols.append(np.tile([128, 128, 128], (px.size, 1)))
    labs.append(np.zeros(px.size, int))
    for lab, cx, col in ((1, -(gap + size) / 2, [200, 30, 30]), (2, (gap + size) / 2, [30, 30, 200])):
        s = np.arange(0.0, size + 1e-9, spacing)
        a, b = np.meshgrid(s, s)
        a, b = a.ravel(), b.ravel()
        x0, y0 = cx - size / 2, -size / 2
        faces = [np.stack([x0 + a, y0 + b, np.full_like(a, size)], 1),  # top
                 np.stack([x0 + a, np.full_like(a, y0), b], 1),
                 np.stack([x0 + a, np.full_like(a, y0 + size), b], 1),
                 np.stack([np.full_like(a, x0), y0 + a, b], 1),
                 np.stack([np.full_like(a, x0 + size), y0 + a, b], 1)]
        f = np.concatenate(faces)
        parts.append(f)
        cols.append(np.tile(col, (f.shape[0], 1)))
        labs.append(np.full(f.shape[0], lab))
    pts = np.concatenate(parts)
    pts += rng.normal(0.0, 0.001, pts.shape)
    # world (z up) -> a camera 2 m above the origin looking down (z forward = -z world)
    cam = np.stack([pts[:, 0], -pts[:, 1], 2.0 - pts[:, 2]], 1)
    return cam, np.concatenate(cols).astype(np.uint8), np.concatenate(labs)
