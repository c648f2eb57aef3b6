"""World-space procedural textures from seeded random lattice tables, sampled with OpenCV (fast on small images).

A :class:`TextureBank` holds ``CHANNELS`` independent 256 x 256 tables of uniform values; ``smooth`` is value noise
(bilinear interpolation of a table at lattice coordinates, wrapping every 256 cells), ``cell`` reads one lattice
value per integer cell. Everything is a pure function of the seed and the coordinates, so a surface point looks the
same from every view and every run.
"""
from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

SIZE = 256
CHANNELS = 8
_ROW = 1024  # samples are laid out in rows of this width for cv2.remap


class TextureBank:
    """Random lattice tables of one scene (seeded)."""

    def __init__(self, seed: int) -> None:
        rng = np.random.default_rng(seed)
        self.tables = rng.random((CHANNELS, SIZE, SIZE), dtype=np.float32)

    def smooth(self, u: np.ndarray, v: np.ndarray, k: int = 0) -> np.ndarray:
        """Value noise in [0, 1) of channel ``k`` at lattice coordinates (u, v) (bilinear, period 256; |u|, |v| must
        stay below 30000 lattice units, i.e. OpenCV's fixed-point map range)."""
        u = np.asarray(u, np.float32)
        v = np.asarray(v, np.float32)
        shape, n = u.shape, u.size
        if n == 0:
            return np.zeros(shape, np.float32)
        if n <= _ROW:
            mx, my = u.reshape(1, n), v.reshape(1, n)
        else:  # cv2.remap maps are 2-D: lay samples out in rows of _ROW
            m = -(-n // _ROW) * _ROW
            mx, my = np.zeros(m, np.float32), np.zeros(m, np.float32)
            mx[:n], my[:n] = u.reshape(-1), v.reshape(-1)
            mx, my = mx.reshape(-1, _ROW), my.reshape(-1, _ROW)
        out = cv2.remap(self.tables[k % CHANNELS], mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        return out.reshape(-1)[:n].reshape(shape)

    def cell(self, iu: np.ndarray, iv: np.ndarray, k: int = 0) -> np.ndarray:
        """Uniform [0, 1) value of integer lattice cell (iu, iv) in channel ``k`` (period 256)."""
        iu = np.asarray(iu).astype(np.int64) & (SIZE - 1)
        iv = np.asarray(iv).astype(np.int64) & (SIZE - 1)
        return self.tables[k % CHANNELS][iv, iu]

    def fbm(self, u: np.ndarray, v: np.ndarray, k: int = 0, octaves: int = 2) -> np.ndarray:
        """Fractal sum of ``octaves`` value-noise layers (frequency x2, amplitude /2): zero mean, range about +-1."""
        u = np.asarray(u, np.float32)
        v = np.asarray(v, np.float32)
        out = np.zeros(u.shape, np.float32)
        amp, freq, norm = 1.0, 1.0, 0.0
        for o in range(octaves):
            out += np.float32(amp) * (self.smooth(u * np.float32(freq) + 37.0 * o, v * np.float32(freq), k + o) - 0.5)
            norm += amp
            amp *= 0.5
            freq *= 2.0
        return out * np.float32(2.0 / norm)


@lru_cache(maxsize=32)
def bank(seed: int) -> TextureBank:
    """The (cached) texture bank of an integer seed."""
    return TextureBank(seed)


def fbm(u: np.ndarray, v: np.ndarray, seed: int, octaves: int = 3) -> np.ndarray:
    """Stand-alone fractal value noise at lattice coordinates (u, v) for an integer ``seed``: zero mean, range about
    [-1, 1] (``bank(seed).fbm``)."""
    return bank(int(seed)).fbm(u, v, 0, octaves)
