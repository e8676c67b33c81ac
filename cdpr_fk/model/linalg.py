"""Small dense linear algebra of the hot paths, eager or inside a compiled graph.

The model and the Levenberg–Marquardt solver work on many tiny matrices (``n = 6 + m`` unknowns,
10 for four cables). Eagerly, torch's batched kernels (``@``, LAPACK's Cholesky) are the fastest
way. Inside a graph compiled by inductor (``torch.compile``, the ahead-of-time kernels of
:mod:`cdpr_fk.solvers.kernels`), each of them is an external call that inductor cannot fuse
with its neighbours, and at ``B = 1`` the calls cost more than the arithmetic; there the same
operations are written as element-wise products and sums, which inductor fuses into its own
loops. Each function picks its form with :func:`torch.compiler.is_compiling`; both forms are the
same mathematics (tested against each other to roundoff).
"""

from __future__ import annotations

import torch

__all__ = ["matmul", "matmul_constant", "sparse_columns", "spd_solve"]


def matmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a @ b`` (batched, broadcast); under ``torch.compile`` as a product-and-sum, which
    inductor fuses with its neighbours instead of calling an external matmul kernel."""
    if torch.compiler.is_compiling():
        if a.ndim == 1:  # a vector: as a one-row matrix
            return (a[:, None] * b).sum(-2)
        if b.ndim == 1:  # a vector: as a one-column matrix
            return (a * b).sum(-1)
        return (a[..., :, :, None] * b[..., None, :, :]).sum(-2)
    return a @ b


def sparse_columns(table: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The non-zeros of a constant ``(N, K)`` table by column, for :func:`matmul_constant`:
    ``(rows (K, P) int64, values (K, P))``, ``P`` the most non-zeros of a column, shorter columns
    padded with zero values."""
    nz = table != 0
    p = max(1, int(nz.sum(0).max()))
    order = torch.sort(nz.to(torch.int8), dim=0, descending=True, stable=True).indices[:p]
    values = torch.gather(table, 0, order)  # (P, K): the non-zeros first, then zeros
    return order.T.contiguous(), values.T.contiguous()


def matmul_constant(x: torch.Tensor, table: torch.Tensor, columns) -> torch.Tensor:
    """``x @ table`` for a constant ``(N, K)`` table: eagerly one matrix product; compiling,
    only its non-zeros ``columns = sparse_columns(table)`` (a sum of ``P`` gathered products per
    output), which inductor fuses into one loop."""
    if torch.compiler.is_compiling():
        rows, values = columns
        return (x[..., rows] * values).sum(-1)
    return x @ table


def spd_solve(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Solve ``a x = b`` for symmetric positive definite ``a`` by its Cholesky factor.

    Args:
        a: ``(..., n, n)`` symmetric (only its lower triangle is read); b: ``(..., n)``.

    Returns:
        ``(x (..., n), ok (...) bool)``: ``ok`` is ``False`` where the factorisation fails (a
        pivot that is not > 0, or not finite: ``a`` is not positive definite to working
        precision, LAPACK ``potrf``'s ``info != 0``); ``x`` is meaningless there.

    Eagerly: :func:`torch.linalg.cholesky_ex` and :func:`torch.cholesky_solve`. Compiling: the
    same factorisation column by column (``L_{:, j} = (a_{:, j} - L_{:, <j} L_{j, <j}) / L_jj``,
    rows above ``j`` zero) and the two triangular substitutions column by column, as a few
    vector operations per column (some 200 graph nodes for ``n = 10``, where one node per entry
    took 800 and most of a kernel's build time), which inductor fuses into loops.
    """
    if not torch.compiler.is_compiling():
        chol, info = torch.linalg.cholesky_ex(a)
        return torch.cholesky_solve(b[..., None], chol)[..., 0], info == 0
    n = a.shape[-1]
    rows = torch.arange(n, device=a.device)
    ok = torch.ones(a.shape[:-2], dtype=torch.bool, device=a.device)
    cols, diag = [], []  # L[:, j] (..., n) with zeros above j; L_jj (...)
    for j in range(n):
        v = a[..., :, j]
        if j:
            prev = torch.stack(cols, -1)  # (..., n, j)
            v = v - (prev * prev[..., j : j + 1, :]).sum(-1)
        pivot = v[..., j]
        good = torch.isfinite(pivot) & (pivot > 0)
        ok = ok & good
        d = torch.sqrt(torch.where(good, pivot, torch.ones_like(pivot)))
        cols.append(torch.where(rows >= j, v / d[..., None], 0.0))
        diag.append(d)
    low = torch.stack(cols, -1)  # (..., n, n)
    r, z = b, []  # L z = b, forward by columns
    for j in range(n):
        zj = r[..., j] / diag[j]
        r = r - zj[..., None] * cols[j]
        z.append(zj)
    r, x = torch.stack(z, -1), [None] * n  # L^T x = z, backward by the rows of L
    for j in range(n - 1, -1, -1):
        xj = r[..., j] / diag[j]
        r = r - xj[..., None] * low[..., j, :]
        x[j] = xj
    return torch.stack(x, -1), ok
