"""The spatially weighted logistic reward of the paper (eqs. 18–22).

* ``mask(shape, kind)`` — the weight W of eq. 18: "pyramid" (paper Fig. 3: 1 - max(|x|, |y|)
  over pixel centres in [-1, 1]^2, highest at the centre) or "forward" (the paper's variant
  that weights the upper quadrant y > |x| — ahead of the canopy — twice as much).
* ``hazard_measure`` — r_bar of eq. 18: sum of g(G, kappa) / 255 * W over sum of W, with the gate
  g of eq. 19 (kappa = 1: free-ground pixels, of value 1, count 0); r_bar is in [0, 1].
* ``HazardMeasure`` — the same r_bar for one weight W, its normalisation computed once (the
  env's per-step form; equal to ``hazard_measure`` to rounding, tested).
* ``logistic`` — f of eq. 21: -L (1 / (1 + exp(-k (z - eps))) - 0.5).
* ``margin_penalty`` — not in the paper: a training shaping that charges a safe touchdown close
  to a hazard boundary, r_fail (1 - c / d) for a clearance c in [0, d), continuing eq. 22's
  r_fail at the edge down to 0 at the margin d.
* ``tailwind_charge`` — not in the paper: a training shaping that charges a safe touchdown
  flown with the wind behind it, -p max(0, w . h) for the mean wind w [m/s] and the canopy's
  horizontal heading h (unit), p [reward per m/s] (a landing into the wind is charged nothing).
"""

from __future__ import annotations

import math

import numpy as np

from ..physics import native

__all__ = ["MASKS", "mask", "gate", "hazard_measure", "HazardMeasure", "logistic", "margin_penalty",
           "tailwind_charge"]

MASKS = ("pyramid", "forward")


def mask(shape: tuple[int, int], kind: str = "pyramid") -> np.ndarray:
    """The weight W (float64, ``shape`` = (V, U)); row 0 is ahead (see ``observation``)."""
    if kind not in MASKS:
        raise ValueError(f"mask_shape must be one of {MASKS}, got {kind!r}")
    rows, cols = shape
    y = 1.0 - (2.0 * np.arange(rows) + 1.0) / rows      # +1 at the top row (ahead)
    x = (2.0 * np.arange(cols) + 1.0) / cols - 1.0      # +1 at the right column
    yy, xx = np.meshgrid(y, x, indexing="ij")
    w = 1.0 - np.maximum(np.abs(xx), np.abs(yy))
    if kind == "forward":
        w = np.where(yy > np.abs(xx), 2.0 * w, w)
    return w


def gate(frame: np.ndarray, kappa: float = 1.0) -> np.ndarray:
    """Eq. 19: x where x > kappa, else 0."""
    f = frame.astype(np.float64)
    return np.where(f > kappa, f, 0.0)


def hazard_measure(frame: np.ndarray, weights: np.ndarray, kappa: float = 1.0) -> float:
    """Eq. 18 on the latest frame, normalised by 255 to [0, 1]."""
    return float(np.sum(gate(frame, kappa) * weights) / (255.0 * np.sum(weights)))


class HazardMeasure:
    """``hazard_measure(frame, weights, kappa)`` as a callable of the frame: W flattened and
    1 / (255 sum W) kept, the gated frame x [x > kappa] dotted with W (for integer frames the
    test is x > floor(kappa), the same for integers and cheaper than a float comparison).  A
    C-contiguous uint8 frame is summed by the compiled kernel (``physics.native.gated_dot``,
    in pixel order: equal to the numpy dot up to rounding) where it is available and
    ``native`` is true; ``hazard_measure`` stays the specification."""

    def __init__(self, weights: np.ndarray, kappa: float = 1.0, native: bool = True):
        self.shape = weights.shape
        self.kappa = kappa
        self.native = native
        #: floor(kappa): the gate of integer intensities
        self.floor = int(math.floor(kappa))
        self._weights = np.ascontiguousarray(weights, dtype=np.float64).ravel()
        #: data address of the flattened float64 W (for ``physics.native``)
        self.weights_address = self._weights.ctypes.data
        #: 1 / (255 sum W): eq. 18's normalisation of the gated sum
        self.scale = 1.0 / (255.0 * float(np.sum(weights)))

    def __call__(self, frame: np.ndarray) -> float:
        if frame.shape != self.shape:
            raise ValueError(f"frame of shape {frame.shape}, weights of shape {self.shape}")
        if self.native and frame.dtype == np.uint8 and frame.flags.c_contiguous:
            total = native.gated_dot(frame, self.weights_address, self.floor)
            if total is not None:
                return total * self.scale
        x = frame.ravel()
        above = x > (self.floor if x.dtype.kind in "ui" else self.kappa)
        return float(np.dot(x * above, self._weights)) * self.scale


def logistic(z: float, eps: float, scale: float, slope: float) -> float:
    """Eq. 21: f(z, eps; L, k) = -L (1 / (1 + exp(-k (z - eps))) - 0.5)."""
    return -scale * (1.0 / (1.0 + math.exp(-slope * (z - eps))) - 0.5)


def margin_penalty(clearance: float, margin: float, r_fail: float) -> float:
    """The penalty [-] of a safe touchdown at ``clearance`` c [m] (>= 0, the distance to the
    nearest hazard boundary) with margin d [m]: r_fail (1 - c / d) for c < d, else 0 (and 0
    when d = 0: the paper's eq. 22 alone)."""
    if margin <= 0.0 or clearance >= margin:
        return 0.0
    return float(r_fail) * (1.0 - max(float(clearance), 0.0) / float(margin))


def tailwind_charge(wind_xy, heading_xy, penalty: float) -> float:
    """The charge [-] of a safe touchdown with heading ``heading_xy`` (horizontal unit vector,
    world frame) in the mean wind ``wind_xy`` [m/s, world frame]: -penalty x the tailwind
    component max(0, w . h) [m/s]; 0 when ``penalty`` is 0 (eq. 22 alone) or the wind is
    ahead of or across the canopy."""
    tail = float(wind_xy[0]) * float(heading_xy[0]) + float(wind_xy[1]) * float(heading_xy[1])
    return -float(penalty) * max(tail, 0.0) if penalty > 0.0 else 0.0
