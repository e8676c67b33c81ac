"""Shape helpers for the hot paths.

``torch.broadcast_shapes`` goes through torch's symbolic-shape reference implementation, which
is slow in eager mode; the model and the LM call it several times per iteration. This is the
same rule in plain Python. It runs alike inside the compiled kernels' trace (their shapes are
static: plain integers), so it needs no compiled form; the one module with a compiled form of
its operations is :mod:`cdpr_fk.model.linalg`.
"""

from __future__ import annotations

import torch

__all__ = ["broadcast_shapes"]


def broadcast_shapes(*shapes) -> torch.Size:
    """The broadcast of ``shapes`` (NumPy / torch rules), as :func:`torch.broadcast_shapes`.

    Raises:
        RuntimeError: shapes that cannot be broadcast (the error torch raises).
    """
    first = tuple(shapes[0])
    if all(tuple(s) == first for s in shapes[1:]):
        return torch.Size(first)
    ndim = max(len(s) for s in shapes)
    out = [1] * ndim
    for s in shapes:
        offset = ndim - len(s)
        for i, d in enumerate(s):
            j = offset + i
            if d == 1:
                continue
            if out[j] == 1:
                out[j] = d
            elif out[j] != d:
                raise RuntimeError(
                    f"shapes {[tuple(x) for x in shapes]} cannot be broadcast together"
                )
    return torch.Size(out)
