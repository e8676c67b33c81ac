"""Static samples of a recording: where the platform rests, one sample per rest.

A sample is *static* when, over a window of ``±window_s`` around it, **every** reading of the
recording stays close to its own value there: the cable lengths and each sensor present
(swivel angles, inclinometer, yaw, load cells). Each reading ``x`` has a rate threshold ``v``
[its unit per second]: the sample is static when ``max_j |x_j - x_k| <= v (t_last - t_first)``
over the window, for every channel of every reading. Cable speeds alone do not suffice: with
the winches locked (a platform swung by hand, a robot pushed) every cable length is constant
while the platform moves; its swivels, inclinometer and load cells are what see the motion.

The default thresholds (:data:`STATIC_RATES`), for the default ``±1 s`` window (what a reading
may change by over the window is twice its rate threshold):

* ``lengths`` 2 mm/s: the platform's speed that the objective's length deviation (a few mm)
  takes two seconds to notice;
* ``swivels`` 2e-3 rad/s (0.11°/s): a swivel turns with the cable's vertical plane, at about the
  platform's lateral speed over the horizontal exit-to-anchor distance (about a metre): the same
  2 mm/s. Encoder noise at a rest is 0.003–0.02° (far below the 0.23° the window allows);
* ``inclinometer``, ``yaw`` 0.02 rad/s (1.1°/s): an inclinometer reads a resting platform's
  residual sway and its own noise, ±0.5° on a real IRMA4U at 100 Hz (0.012–0.016 rad/s by this
  measure at its rest), while a platform swung by hand turns faster than 0.03 rad/s in 99 % of
  its samples by the same measure;
* ``load_cells`` 5 N/s: 10 N over the window, 8 % of IRMA4U's weight (127 N) and about four
  times the largest noise excursion of its load cells at a rest (σ 0.2–1.4 N); a swinging
  platform's tensions change by tens of newtons a second.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import torch

from ..data import PathData
from ..model.checks import is_positive_number
from ..model.sensors import SENSORS

__all__ = ["STATIC_RATES", "pick_samples", "static_mask", "static_samples"]

log = logging.getLogger(__name__)

STATIC_RATES = {
    "lengths": 2e-3,
    "swivels": 2e-3,
    "inclinometer": 0.02,
    "yaw": 0.02,
    "load_cells": 5.0,
}
"""Default rate thresholds of a static sample, per reading: lengths [m/s], swivels,
inclinometer, yaw [rad/s], load cells [N/s] (module docstring)."""


def _thresholds(speed, rates) -> dict[str, float]:
    """The rate threshold of every reading (``speed`` the lengths'), checked."""
    if not is_positive_number(speed):
        raise ValueError(f"static_samples: speed must be a number > 0, got {speed!r}")
    if rates is not None and not isinstance(rates, Mapping):
        raise ValueError(
            "static_samples: rates must be a mapping {sensor: rate} (e.g. {swivels: 0.002}"
            f" [rad/s]) or null, got {rates!r}"
        )
    out = dict(STATIC_RATES, lengths=float(speed))
    for name, rate in (rates or {}).items():
        if name not in SENSORS:
            raise ValueError(
                f"static_samples: rates.{name}: not a sensor (known: {list(SENSORS)}; the"
                " lengths' threshold is speed)"
            )
        if not is_positive_number(rate):
            raise ValueError(
                f"static_samples: rates.{name} must be a number > 0 [unit/s], got {rate!r}"
            )
        out[name] = float(rate)
    return out


def _window_extreme(x: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, fn) -> torch.Tensor:
    """``fn`` (``torch.maximum`` / ``torch.minimum``) of ``x[lo_k : hi_k + 1]`` for every ``k``
    (``x`` (N,), ``lo, hi`` (N,) int64): a sparse table, ``O(N log N)``."""
    levels = [x]
    while 2 ** len(levels) <= len(x):
        prev, half = levels[-1], 2 ** (len(levels) - 1)
        levels.append(fn(prev[:-half], prev[half:]))
    size = hi - lo + 1
    j = torch.floor(torch.log2(size.to(torch.float64))).long()
    out = torch.empty_like(x)
    for level in torch.unique(j).tolist():
        at = j == level
        table = levels[level]
        out[at] = fn(table[lo[at]], table[hi[at] - 2**level + 1])
    return out


def static_mask(
    data: PathData, speed: float = 2e-3, window_s: float = 1.0, rates=None
) -> torch.Tensor:
    """Which samples of a recording are static: every reading changes slower than its rate
    threshold over the window (module docstring).

    Args:
        data: a recording with ``time`` [s] (without it, one sample per unit of index) and any
            of the sensors of :data:`~cdpr_fk.model.SENSORS`; every reading present is used.
        speed: largest cable speed of a static sample [m/s].
        window_s: half-width of the window [s].
        rates: ``{sensor: threshold}`` [rad/s for swivels, inclinometer, yaw; N/s for load
            cells], overriding :data:`STATIC_RATES` (a sensor not given keeps its default; a
            sensor the data lacks is not used).

    Returns:
        ``(N,)`` bool (``False`` for a sample whose window holds no other sample).

    Raises:
        ValueError: ``speed``, ``window_s`` or a rate not a number > 0, an unknown sensor in
            ``rates``, or a decreasing ``time``.
    """
    limits = _thresholds(speed, rates)
    if not is_positive_number(window_s):
        raise ValueError(f"static_samples: window_s must be a number > 0, got {window_s!r}")
    lengths = torch.as_tensor(data.lengths, dtype=torch.float64).cpu()
    n = lengths.shape[0]
    time = (
        torch.arange(n, dtype=torch.float64)
        if data.time is None
        else torch.as_tensor(data.time, dtype=torch.float64).cpu()
    )
    if n > 1 and not bool((time[1:] >= time[:-1]).all()):
        raise ValueError("static_samples: the recording's time must not decrease")
    lo = torch.searchsorted(time, time - window_s)
    hi = torch.searchsorted(time, time + window_s, right=True) - 1
    span = time[hi] - time[lo]
    windowed = hi > lo
    still = windowed.clone()
    readings = {"lengths": lengths}
    for name, values in (data.sensors or {}).items():
        readings[name] = torch.as_tensor(values, dtype=torch.float64).cpu().reshape(n, -1)
    moving = {}
    for name, values in readings.items():
        ok = torch.ones(n, dtype=torch.bool)
        for x in values.unbind(-1):
            top = _window_extreme(x, lo, hi, torch.maximum)
            bottom = _window_extreme(x, lo, hi, torch.minimum)
            ok &= torch.maximum(top - x, x - bottom) <= limits[name] * span
        moving[name] = int((~ok & windowed).sum())
        still &= ok
    log.info(
        "static_samples: %d of %d samples static (window ±%g s); samples each reading"
        " rules out alone (its rate threshold): %s",
        int(still.sum()),
        n,
        window_s,
        ", ".join(f"{k} {v} ({limits[k]:g}/s)" for k, v in moving.items()),
    )
    return still


def static_samples(
    data: PathData, speed: float = 2e-3, window_s: float = 1.0, rates=None
) -> torch.Tensor:
    """Indices of one sample per static phase of a recording: the middle of each run of
    consecutive samples that :func:`static_mask` calls static (every reading, the cable
    lengths and each sensor present, changing slower than its rate threshold over
    ``±window_s``).

    Args:
        data, speed, window_s, rates: as :func:`static_mask`.

    Returns:
        ``(K,)`` int64 row indices, in order (empty when no sample is static).

    Raises:
        ValueError: as :func:`static_mask`.
    """
    still = static_mask(data, speed, window_s, rates).to(torch.int8)
    edges = torch.diff(torch.cat([torch.zeros(1, dtype=torch.int8), still, still.new_zeros(1)]))
    first = torch.nonzero(edges == 1).flatten()
    last = torch.nonzero(edges == -1).flatten() - 1
    return ((first + last) // 2).to(torch.int64)


def pick_samples(data: PathData, samples, speed=2e-3, window_s=1.0, rates=None):
    """The ``samples`` argument of :func:`~cdpr_fk.calibration.calibrate` from a config's
    ``calibrate.samples``: ``None`` (every row) and a list of rows pass through; ``"static"``
    is :func:`static_samples` (with ``speed``, ``window_s``, ``rates``).

    Returns:
        ``None``, the list, or ``(K,)`` int64 rows.

    Raises:
        ValueError: another string, or ``"static"`` on a recording with no static sample (the
            message names the file, its length and what to change).
    """
    if not isinstance(samples, str):
        return samples
    if samples != "static":
        raise ValueError(f"calibrate.samples must be null, static or row indices, got {samples!r}")
    rows = static_samples(data, speed, window_s, rates)
    if len(rows) == 0:
        where = f"{data.path}: " if data.path else ""
        span = "" if data.time is None else f", {float(data.time[-1] - data.time[0]):.4g} s"
        raise ValueError(
            f"calibrate: {where}none of the {len(data)} samples{span} is static: over"
            f" ±{window_s:g} s some reading (cable lengths, swivels, inclinometer, yaw or load"
            " cells) always changes faster than its threshold (calibrate.static_speed,"
            " calibrate.static_rates); record rests of a few seconds or give rows"
            " (calibrate.samples=[...])"
        )
    return rows
