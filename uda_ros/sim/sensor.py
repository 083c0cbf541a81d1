"""Sensor models: a structured-light depth camera and a consumer RGB camera.

Depth (Kinect v1-like, as in ScanNet): z-dependent Gaussian noise with std a + b (z - 0.4)^2
(Nguyen et al. 2012), no return at grazing incidence, through window panes (their frames and sills
do return), below the minimum and beyond the maximum range, isolated dropouts and small hole blobs,
dropouts along depth edges, mm quantisation.

RGB: residual white-balance cast, partial auto-exposure with slow drift, vignetting, slight blur,
shot + read noise, saturation / contrast / gamma tone curve, 8-bit quantisation.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from uda_ros.sim.appearance import CameraStyle
from uda_ros.sim.config import SimConfig

_LUMA = (0.2126, 0.7152, 0.0722)


def _luma(img: np.ndarray) -> np.ndarray:
    # Explicit weighted sum: `img @ weights` goes through BLAS, which is slow for this shape.
    return img[..., 0] * np.float32(_LUMA[0]) + img[..., 1] * np.float32(_LUMA[1]) + img[..., 2] * np.float32(_LUMA[2])


@dataclass(frozen=True)
class ScanCamera:
    """Per-scan camera state: white-balance gains and the exposure drift of every frame."""

    wb_gain: np.ndarray  # (3,) float32
    exposure_drift: np.ndarray  # (frames,) float32 log-gain


def scan_camera(style: CameraStyle, frames: int, period_s: float, rng: np.random.Generator) -> ScanCamera:
    gain = np.asarray(style.wb_residual) * (1.0 + rng.normal(0.0, style.wb_jitter, 3))
    t = np.arange(frames) * period_s
    drift = np.zeros(frames)
    for period in (7.0, 17.0, 41.0):  # slow, smooth exposure changes (auto-exposure hunting)
        drift += np.sin(2 * np.pi * t / (period * rng.uniform(0.8, 1.25)) + rng.uniform(0, 2 * np.pi))
    drift *= style.exposure_jitter / np.sqrt(1.5)
    return ScanCamera((gain / gain.mean()).astype(np.float32), drift.astype(np.float32))


@lru_cache(maxsize=4)
def _vignette(width: int, height: int, strength: float) -> np.ndarray:
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    r2 = ((x - (width - 1) / 2) ** 2 + (y - (height - 1) / 2) ** 2) / (((width - 1) / 2) ** 2 + ((height - 1) / 2) ** 2)
    return (1.0 - strength * r2**1.5).astype(np.float32)[..., None]


def rgb_measurement(radiance: np.ndarray, style: CameraStyle, cam: ScanCamera, frame_index: int,
                    rng: np.random.Generator) -> np.ndarray:
    """Linear radiance (H, W, 3) -> uint8 RGB image."""
    h, w = radiance.shape[:2]
    img = radiance * cam.wb_gain
    mean = float(np.mean(_luma(img)))
    # Auto-exposure that only partly normalises (bright views stay brighter), plus drift.
    gain = (style.exposure_key / max(mean, 1e-4)) ** 0.85 * style.exposure_key ** 0.15
    img = img * np.float32(gain * np.exp(cam.exposure_drift[frame_index]))
    img *= _vignette(w, h, style.vignetting)
    sigma = style.blur_sigma * w / 320.0
    img = cv2.GaussianBlur(img, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    noise = rng.standard_normal((h, w, 3), dtype=np.float32)
    img = img + noise * (style.shot_noise * np.sqrt(np.maximum(img, 0.0)) + style.read_noise)
    luma = _luma(img)[..., None]
    img = luma + (img - luma) * np.float32(style.saturation)
    img = np.power(np.clip(img, 0.0, None) / (1.0 + 0.15 * img), np.float32(1.0 / style.gamma))  # soft shoulder
    img = 0.5 + (img - 0.5) * np.float32(style.contrast)
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)


def depth_measurement(z: np.ndarray, cos_incidence: np.ndarray, transparent: np.ndarray, cfg: SimConfig,
                      rng: np.random.Generator) -> np.ndarray:
    """True z-depth (H, W) -> measured depth in metres (float32, mm steps, 0 = no measurement)."""
    h, w = z.shape
    sigma = cfg.depth_noise_a_m + cfg.depth_noise_b * (z - 0.4) ** 2
    meas = z + rng.standard_normal((h, w), dtype=np.float32) * sigma.astype(np.float32)
    hole = (z <= 0) | (z < cfg.depth_min_m) | (meas > cfg.depth_max_m)
    hole |= cos_incidence < np.cos(np.deg2rad(cfg.grazing_deg))
    hole |= transparent
    hole |= rng.random((h, w), dtype=np.float32) < cfg.depth_dropout
    # Edges: the projector and the IR camera see the scene from 7.5 cm apart, so pixels on the far
    # side of a depth step are often unmeasured.
    step = np.zeros_like(z)
    step[:, 1:] = np.abs(np.diff(z, axis=1))
    edge = step > 0.05 * np.maximum(z, 0.5)
    hole |= edge & (rng.random((h, w), dtype=np.float32) < 0.6)
    # A few small blobs of missing depth (dark or specular spots).
    n_blobs = int(rng.poisson(2.0 * h * w / 76800))
    if n_blobs:
        yy, xx = np.mgrid[0:h, 0:w]
        for cy, cx, r in zip(rng.integers(0, h, n_blobs), rng.integers(0, w, n_blobs),
                             rng.uniform(1.0, 3.5, n_blobs) * w / 320.0, strict=True):
            k = int(np.ceil(r))
            y0, y1, x0, x1 = max(0, cy - k), min(h, cy + k + 1), max(0, cx - k), min(w, cx + k + 1)
            hole[y0:y1, x0:x1] |= (yy[y0:y1, x0:x1] - cy) ** 2 + (xx[y0:y1, x0:x1] - cx) ** 2 <= r * r
    meas = np.round(meas * 1000.0) / 1000.0
    return np.where(hole, 0.0, meas).astype(np.float32)
