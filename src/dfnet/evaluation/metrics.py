"""Pose-error summaries: medians, means and threshold accuracies (the field's conventions)."""

from __future__ import annotations

import numpy as np

from dfnet.geometry import error_medians

INDOOR_THRESHOLDS = ((0.02, 2.0), (0.05, 5.0), (0.10, 10.0))
"""(metres, degrees) pairs reported for every scene."""
OUTDOOR_THRESHOLDS = ((0.25, 2.0), (0.5, 5.0), (5.0, 10.0))
"""Added for outdoor scenes (Cambridge-style)."""


def threshold_key(t_m: float, r_deg: float) -> str:
    """'5cm_5deg', '0.25m_2deg', ... : metres below 1 m are written in cm."""
    t = f"{t_m * 100:g}cm" if t_m < 0.2 else f"{t_m:g}m"
    return f"{t}_{r_deg:g}deg"


def summarize_errors(t_err_m, r_err_deg, *, outdoor: bool = False) -> dict:
    """Median/mean translation (m) and rotation (deg) errors, share of frames within each threshold, n.

    Keys: ``median_t_m``, ``median_r_deg``, ``mean_t_m``, ``mean_r_deg``, ``acc`` (threshold key ->
    fraction in [0, 1], a frame counts when both its errors are within), ``n``.
    """
    t = np.asarray(t_err_m, dtype=np.float64).reshape(-1)
    r = np.asarray(r_err_deg, dtype=np.float64).reshape(-1)
    if t.shape != r.shape:
        raise ValueError(f"translation and rotation errors differ in length: {t.shape} vs {r.shape}")
    if t.size == 0:
        raise ValueError("no frames to summarise")
    thresholds = INDOOR_THRESHOLDS + (OUTDOOR_THRESHOLDS if outdoor else ())
    acc = {threshold_key(tm, rd): float(np.mean((t <= tm) & (r <= rd))) for tm, rd in thresholds}
    median_t, median_r = error_medians(t, r)
    return {
        "median_t_m": median_t,
        "median_r_deg": median_r,
        "mean_t_m": float(np.mean(t)),
        "mean_r_deg": float(np.mean(r)),
        "acc": acc,
        "n": int(t.size),
    }
