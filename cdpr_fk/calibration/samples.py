"""Static samples of a recording: where the platform rests, one sample per rest."""

from __future__ import annotations

import torch

from ..data import PathData

__all__ = ["static_samples"]


def static_samples(data: PathData, speed: float = 2e-3, window_s: float = 1.0) -> torch.Tensor:
    """Indices of one sample per static phase of a recording (the middle of each run of samples
    whose cable lengths all change slower than ``speed`` over ``window_s`` either side).

    Args:
        data: a recording with ``time`` [s] (without it, one sample per unit of index).
        speed: largest cable speed of a static sample [m/s].
        window_s: half-width of the window [s].

    Returns:
        ``(K,)`` int64 row indices, in order.

    Raises:
        ValueError: ``speed`` or ``window_s`` not > 0, or a decreasing ``time``.
    """
    for name, value in (("speed", speed), ("window_s", window_s)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise ValueError(f"static_samples: {name} must be a number > 0, got {value!r}")
    lengths = torch.as_tensor(data.lengths)
    n = lengths.shape[0]
    time = (
        torch.arange(n, dtype=lengths.dtype)
        if data.time is None
        else torch.as_tensor(data.time, dtype=lengths.dtype)
    )
    if n > 1 and not bool((time[1:] >= time[:-1]).all()):
        raise ValueError("static_samples: the recording's time must not decrease")
    first = torch.searchsorted(time, time - window_s).tolist()
    last = (torch.searchsorted(time, time + window_s, right=True) - 1).tolist()
    still = torch.zeros(n, dtype=torch.bool)
    for k in range(n):
        lo, hi = first[k], last[k]
        if hi == lo:
            continue
        span = float(time[hi] - time[lo])
        moved = float((lengths[lo : hi + 1] - lengths[k]).abs().amax())
        still[k] = moved <= speed * span
    out, k = [], 0
    while k < n:
        if not still[k]:
            k += 1
            continue
        j = k
        while j + 1 < n and still[j + 1]:
            j += 1
        out.append((k + j) // 2)
        k = j + 1
    return torch.tensor(out, dtype=torch.int64)
