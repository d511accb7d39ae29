"""Colour conversions for the merging stage: sRGB -> CIELAB (D65) and the CIEDE2000 difference.

The Lab conversion follows OpenCV's ``COLOR_RGB2Lab`` for float input (sRGB gamma, D65 white), which the
Verdoja et al. code uses; CIEDE2000 follows Sharma, Wu, Dalal (2005).
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["LAB_RANGE", "RGB_RANGE", "ciede2000", "ciede2000_scalar", "lab_scalar", "rgb_to_lab"]

# Normalisers of the Verdoja et al. code: largest CIEDE2000 between sRGB colours, and |(255, 255, 255)|.
LAB_RANGE = 137.3607
RGB_RANGE = 441.672943

_M = np.array([[0.412453, 0.357580, 0.180423],
               [0.212671, 0.715160, 0.072169],
               [0.019334, 0.119193, 0.950227]])
_WHITE = np.array([0.950456, 1.0, 1.088754])


def rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """Convert (..., 3) sRGB in 0..255 to CIELAB (L in 0..100)."""
    c = np.clip(np.asarray(rgb, dtype=np.float64) / 255.0, 0.0, 1.0)
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    xyz = lin @ _M.T / _WHITE
    f = np.where(xyz > 0.008856, np.cbrt(xyz), 7.787 * xyz + 16.0 / 116.0)
    L = np.where(xyz[..., 1] > 0.008856, 116.0 * f[..., 1] - 16.0, 903.3 * xyz[..., 1])
    a = 500.0 * (f[..., 0] - f[..., 1])
    b = 200.0 * (f[..., 1] - f[..., 2])
    return np.stack([L, a, b], axis=-1)


def ciede2000(lab1: np.ndarray, lab2: np.ndarray, kl: float = 1.0, kc: float = 1.0,
              kh: float = 1.0) -> np.ndarray:
    """CIEDE2000 colour difference between broadcastable (..., 3) Lab arrays."""
    lab1 = np.asarray(lab1, dtype=np.float64)
    lab2 = np.asarray(lab2, dtype=np.float64)
    L1, a1, b1 = lab1[..., 0], lab1[..., 1], lab1[..., 2]
    L2, a2, b2 = lab2[..., 0], lab2[..., 1], lab2[..., 2]
    c_mean = (np.hypot(a1, b1) + np.hypot(a2, b2)) / 2.0
    g = 0.5 * (1.0 - np.sqrt(c_mean**7 / (c_mean**7 + 25.0**7)))
    ap1, ap2 = (1.0 + g) * a1, (1.0 + g) * a2
    cp1, cp2 = np.hypot(ap1, b1), np.hypot(ap2, b2)
    cp_prod = cp1 * cp2
    hp1 = np.where((ap1 == 0) & (b1 == 0), 0.0, np.mod(np.arctan2(b1, ap1), 2 * np.pi))
    hp2 = np.where((ap2 == 0) & (b2 == 0), 0.0, np.mod(np.arctan2(b2, ap2), 2 * np.pi))
    dL = L2 - L1
    dC = cp2 - cp1
    dhp = hp2 - hp1
    dhp = np.where(dhp > np.pi, dhp - 2 * np.pi, np.where(dhp < -np.pi, dhp + 2 * np.pi, dhp))
    dhp = np.where(cp_prod == 0, 0.0, dhp)
    dH = 2.0 * np.sqrt(cp_prod) * np.sin(dhp / 2.0)
    Lp = (L1 + L2) / 2.0
    Cp = (cp1 + cp2) / 2.0
    hp = (hp1 + hp2) / 2.0
    hp = np.where(np.abs(hp1 - hp2) > np.pi, hp - np.pi, hp)
    hp = np.where(hp < 0, hp + 2 * np.pi, hp)
    hp = np.where(cp_prod == 0, hp1 + hp2, hp)
    lpm = (Lp - 50.0) ** 2
    t = (1.0 - 0.17 * np.cos(hp - np.pi / 6) + 0.24 * np.cos(2 * hp) + 0.32 * np.cos(3 * hp + np.pi / 30)
         - 0.20 * np.cos(4 * hp - np.deg2rad(63.0)))
    dtheta = np.deg2rad(30.0) * np.exp(-(((np.rad2deg(hp) - 275.0) / 25.0) ** 2))
    rc = 2.0 * np.sqrt(Cp**7 / (Cp**7 + 25.0**7))
    sl = kl * (1.0 + 0.015 * lpm / np.sqrt(20.0 + lpm))
    sc = kc * (1.0 + 0.045 * Cp)
    sh = kh * (1.0 + 0.015 * Cp * t)
    rt = -np.sin(2.0 * dtheta) * rc
    return np.sqrt((dL / sl) ** 2 + (dC / sc) ** 2 + (dH / sh) ** 2 + rt * (dC / sc) * (dH / sh))


@nb.njit(cache=True)
def lab_scalar(r: float, g: float, b: float) -> tuple[float, float, float]:
    """``rgb_to_lab`` for one colour (0..255), for compiled loops."""
    out = [0.0, 0.0, 0.0]
    for k, c in enumerate((r, g, b)):
        c = min(max(c / 255.0, 0.0), 1.0)
        out[k] = c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4
    f = [0.0, 0.0, 0.0]
    y = 0.0
    for k in range(3):
        t = (_M[k, 0] * out[0] + _M[k, 1] * out[1] + _M[k, 2] * out[2]) / _WHITE[k]
        if k == 1:
            y = t
        f[k] = np.cbrt(t) if t > 0.008856 else 7.787 * t + 16.0 / 116.0
    lum = 116.0 * f[1] - 16.0 if y > 0.008856 else 903.3 * y
    return lum, 500.0 * (f[0] - f[1]), 200.0 * (f[1] - f[2])


@nb.njit(cache=True)
def ciede2000_scalar(l1: float, a1: float, b1: float, l2: float, a2: float, b2: float) -> float:
    """``ciede2000`` (kL = kC = kH = 1) for one pair, for compiled loops."""
    c_mean = (np.hypot(a1, b1) + np.hypot(a2, b2)) / 2.0
    g = 0.5 * (1.0 - np.sqrt(c_mean**7 / (c_mean**7 + 25.0**7)))
    ap1, ap2 = (1.0 + g) * a1, (1.0 + g) * a2
    cp1, cp2 = np.hypot(ap1, b1), np.hypot(ap2, b2)
    cp_prod = cp1 * cp2
    hp1 = 0.0 if (ap1 == 0 and b1 == 0) else np.arctan2(b1, ap1) % (2 * np.pi)
    hp2 = 0.0 if (ap2 == 0 and b2 == 0) else np.arctan2(b2, ap2) % (2 * np.pi)
    dl = l2 - l1
    dc = cp2 - cp1
    dhp = hp2 - hp1
    if dhp > np.pi:
        dhp -= 2 * np.pi
    elif dhp < -np.pi:
        dhp += 2 * np.pi
    if cp_prod == 0:
        dhp = 0.0
    dh = 2.0 * np.sqrt(cp_prod) * np.sin(dhp / 2.0)
    lp = (l1 + l2) / 2.0
    cp = (cp1 + cp2) / 2.0
    hp = (hp1 + hp2) / 2.0
    if abs(hp1 - hp2) > np.pi:
        hp -= np.pi
    if hp < 0:
        hp += 2 * np.pi
    if cp_prod == 0:
        hp = hp1 + hp2
    lpm = (lp - 50.0) ** 2
    t = (1.0 - 0.17 * np.cos(hp - np.pi / 6) + 0.24 * np.cos(2 * hp) + 0.32 * np.cos(3 * hp + np.pi / 30)
         - 0.20 * np.cos(4 * hp - np.deg2rad(63.0)))
    dtheta = np.deg2rad(30.0) * np.exp(-(((np.rad2deg(hp) - 275.0) / 25.0) ** 2))
    rc = 2.0 * np.sqrt(cp**7 / (cp**7 + 25.0**7))
    sl = 1.0 + 0.015 * lpm / np.sqrt(20.0 + lpm)
    sc = 1.0 + 0.045 * cp
    sh = 1.0 + 0.015 * cp * t
    rt = -np.sin(2.0 * dtheta) * rc
    return np.sqrt((dl / sl) ** 2 + (dc / sc) ** 2 + (dh / sh) ** 2 + rt * (dc / sc) * (dh / sh))
