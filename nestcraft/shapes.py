"""Synthetic closed test shapes shared by tests and benchmarks (model units; millimetres by convention)."""

from __future__ import annotations

import numpy as np

from nestcraft.geometry.creation import icosphere


def bumpy(level: int = 5, seed: int = 0, bumps: int = 12, max_freq: float = 6.0, scale=50.0,
          centre=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere (subdivision `level`) with `bumps` seeded sinusoidal ripples, scaled (per axis if a
    triple) and moved to `centre`: blobby and genus 0."""
    V, F = icosphere(level)
    rng = np.random.default_rng(seed)
    r = np.ones(len(V))
    for _ in range(bumps):
        d = rng.standard_normal(3)
        d /= np.linalg.norm(d)
        r += 0.04 * np.sin(rng.uniform(2, max_freq) * (V @ d) + rng.uniform(0, 6.3))
    return V * r[:, None] * np.asarray(scale) + np.asarray(centre), F


def bumpy_sphere(level: int = 5, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Radius ~50 with 12 bumps: the approximation tests' and benchmarks' blob."""
    return bumpy(level, seed)


def bean(level: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Elongated, with a waist and a deep dent on one side (a concavity a hull would bridge)."""
    V, F = icosphere(level)
    V = V * [1.8, 1.0, 0.9]
    x = V[:, 0]
    V[:, 1] -= 0.7 * np.exp(-(x**2 + V[:, 2] ** 2) / 0.35) * (V[:, 1] > -0.2) * (V[:, 1] + 0.2)
    V[:, 2] *= 1 - 0.35 * np.exp(-((x / 0.5) ** 2))
    return V * 40, F
