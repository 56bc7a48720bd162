"""yt's image scaling and PNG writing (``ImageArray.rescale``,
``add_background_color``, ``write_bitmap``), step by step as yt 4.4.3 does
them so the bytes agree, and its image enhancement for line drawing.

Arrays are yt's ``[i, j, channel]`` (the first index runs across the
image); the PNG's row ``r``, column ``c`` is ``[c, r]``.
"""

import os

import numpy as np

from . import _brickcast
from .errors import InputError

_BACKGROUNDS = {"black": (0.0, 0.0, 0.0, 1.0), "white": (1.0, 1.0, 1.0, 1.0), None: (0.0, 0.0, 0.0, 0.0)}


def rescale(a, cmax=None, amax=None):
    """RGB by ``1/max(R+G+B)``, alpha by ``1/max(A)``, then clipped to [0, 1]."""
    out = np.array(a, dtype=np.float64, copy=True)
    if cmax is None:
        cmax = a[:, :, :3].sum(axis=2).max()
    if cmax > 0.0:
        out[:, :, :3] = a[:, :, :3] * (1.0 / cmax)
    if a.shape[2] == 4:
        if amax is None:
            amax = a[:, :, 3].max()
        if amax > 0.0:
            out[:, :, 3] = a[:, :, 3] * (1.0 / amax)
    return np.clip(out, 0.0, 1.0)


def add_background(a, background="black"):
    """Composite over a background colour (``black``, ``white``, None or RGBA)."""
    bg = _BACKGROUNDS[background] if background in _BACKGROUNDS else tuple(background)
    out = np.array(a, dtype=np.float64, copy=True)
    for i in range(3):
        out[:, :, i] = a[:, :, i] * a[:, :, 3]
        out[:, :, i] += bg[i] * bg[3] * (1.0 - a[:, :, 3])
    out[:, :, 3] = a[:, :, 3] + bg[3] * (1.0 - a[:, :, 3])
    return out


def enhance(a, stdval=6.0):
    """yt's ``enhance_rgba``: scale to mean + 6 std of the non-zero values."""
    a = np.array(a, dtype=np.float64, copy=True)
    nzc = a[:, :, :3][a[:, :, :3] > 0.0]
    cmax = nzc.mean() + stdval * nzc.std() if nzc.size else None
    nza = a[:, :, 3][a[:, :, 3] > 0.0]
    if nza.size == 0:
        a[:, :, 3] = 1.0
        amax = 1.0
    else:
        amax = nza.mean() + stdval * nza.std()
    return np.clip(rescale(a, cmax=cmax, amax=amax), 0.0, 1.0)


def to_bytes(b, sigma_clip=None):
    """``write_bitmap``'s 8 bits: RGB by the maximum (or mean + sigma std of
    the non-zero values), truncated; alpha ``255 A``. ``b`` is ``[r, c, ch]``."""
    alpha = (255 * b[:, :, 3]).astype("uint8")[:, :, None]
    if sigma_clip is not None:
        nz = b[:, :, :3][b[:, :, :3] > 0.0]
        mv = nz.mean() + sigma_clip * nz.std() if nz.size else 0.0
    else:
        mv = b[:, :, :3].max()
    if mv == 0.0:
        mv = 1.0
    rgb = (np.clip(b[:, :, :3] / mv, 0.0, 1.0) * 255).astype("uint8")
    return np.ascontiguousarray(np.concatenate([rgb, alpha], axis=-1))


def write_yt_png(a, filename, sigma_clip=None, background="black", rescale_first=True):
    """``ImageArray.write_png``: rescale, background, 8 bits; ``.png`` is
    appended when the name lacks it. ``a`` is ``[i, j, 4]``."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise InputError(f"write_png {filename}: needs an (nx, ny, 3 or 4) image, got shape {a.shape}")
    if a.shape[2] == 3:
        a = np.concatenate([a, np.ones(a.shape[:2] + (1,))], axis=-1)
    filename = os.fspath(filename)
    if not filename.endswith(".png"):
        filename += ".png"
    b = rescale(a) if rescale_first else a
    b = add_background(b, background)
    _brickcast.write_png8(filename, to_bytes(b.swapaxes(0, 1), sigma_clip))
    return filename
