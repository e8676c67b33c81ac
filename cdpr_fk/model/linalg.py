"""Small dense linear algebra of the hot paths, eager or inside a compiled graph.

The model and the Levenberg–Marquardt solver work on many tiny matrices (``n = 6 + m`` unknowns,
10 for four cables). Eagerly, torch's batched kernels (``@``, LAPACK's Cholesky) are the fastest
way. Inside a graph compiled by inductor (``torch.compile``, the ahead-of-time kernels of
:mod:`cdpr_fk.solvers.kernels`), each of them is an external call that inductor cannot fuse
with its neighbours, and at ``B = 1`` the calls cost more than the arithmetic; there the same
operations are written as element-wise products and sums, which inductor fuses into its own
loops. Each function picks its form with :func:`torch.compiler.is_compiling`; both forms are the
same mathematics (tested against each other to roundoff). The ``*_rows`` forms take each matrix
entry as a ``(B,)`` row of its own (no tensor of more than one row: the fused batch kernel of
:mod:`cdpr_fk.solvers.lm_fused`, whose graph inductor turns into one loop over the batch).
"""

from __future__ import annotations

import torch

__all__ = [
    "gram_batch_last",
    "gram_rows",
    "lu_solve_rows",
    "packed_index",
    "reduce_rows",
    "spd_solve_rows",
    "sum_rows",
    "matmul",
    "matmul_constant",
    "packed_lower",
    "sparse_columns",
    "spd_solve",
    "spd_solve_batch_last",
]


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


# ---------------------------------------------------------------------- batch-last forms
# For large batches the batch is the innermost, contiguous axis: a (n, n, B) stack of matrices
# is n * n rows of B numbers, and each step of a small factorisation is one element-wise pass
# over the batch (no per-matrix call, nothing strided). A symmetric matrix is kept as its
# packed lower triangle: (n (n + 1) / 2, B), row i's entries j <= i at i (i + 1) / 2 + j.

_PACKED: dict = {}


def packed_lower(n: int, device) -> tuple[torch.Tensor, torch.Tensor, tuple]:
    """``(rows, cols, columns)`` of the packed lower triangle of an ``n x n`` matrix: the row
    and column of each packed entry (``(n (n + 1) / 2,)`` int64 each, row-major) and, for each
    column ``j``, the packed indices of its entries ``i >= j`` (the first is the diagonal)."""
    key = (n, device)
    if key not in _PACKED:
        rows, cols = torch.tril_indices(n, n)
        index = torch.full((n, n), -1, dtype=torch.int64)
        index[rows, cols] = torch.arange(rows.numel())
        columns = tuple(index[j:, j].to(device) for j in range(n))
        _PACKED[key] = (rows.to(device), cols.to(device), columns)
    return _PACKED[key]


def gram_batch_last(jac: torch.Tensor, rho: torch.Tensor | None = None):
    """``J^T J`` (packed lower triangle) and, with ``rho``, ``J^T rho`` of batch-last stacks.

    Args:
        jac: ``(k, n, B)`` (``B`` matrices of ``k`` rows and ``n`` columns); rho: ``(k, B)``.

    Returns:
        ``(J^T J (n (n + 1) / 2, B), J^T rho (n, B) or None)``: row ``i`` of the lower triangle
        is one product-and-sum over the rows of ``J`` (:func:`packed_lower` for the layout).
    """
    n = jac.shape[1]
    out = jac.new_zeros((n * (n + 1) // 2,) + jac.shape[2:])
    # row i of the triangle: the sum over J's rows r of J_ri J_r(:i+1), accumulated in place
    # (no temporaries), all i of one r in one call (each call costs as much as a small pass)
    parts = list(out.split(list(range(1, n + 1))))
    rows = jac.unbind(0)
    for row in rows:
        torch._foreach_addcmul_(parts, [row[: i + 1] for i in range(n)], list(row.unbind(0)))
    if rho is None:
        return out, None
    grad = rows[0] * rho[0]
    for row, r in zip(rows[1:], rho.unbind(0)[1:], strict=True):  # one target: one at a time
        grad.addcmul_(row, r)
    return out, grad


def spd_solve_batch_last(
    a: torch.Tensor, b: torch.Tensor, shift: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`spd_solve` of batch-last stacks: ``(a + diag(shift)) x = b`` by the Cholesky
    factor of ``a + diag(shift)``.

    Args:
        a: ``(n (n + 1) / 2, B)`` symmetric matrices as their packed lower triangles
            (:func:`packed_lower`); b: ``(n, B)``; shift: ``(n, B)`` added to the diagonals
            (a damping: ``a`` itself is not changed), or ``None``.

    Returns:
        ``(x (n, B), ok (B,) bool)``: ``ok`` is ``False`` where a pivot is not > 0 or not
        finite (``a`` not positive definite to working precision, LAPACK ``potrf``'s
        ``info != 0``); ``x`` is meaningless there.

    The factorisation column by column, ``L_{j:, j} = (a_{j:, j} - L_{j:, <j} L_{j, <j}) /
    L_jj``, then ``L z = b`` and ``L^T x = z`` by columns, each step one element-wise pass
    over ``B`` (a failed pivot is not replaced: the rest of that matrix is NaN, and flagged).
    """
    n = b.shape[0]
    columns = packed_lower(n, a.device)[2]
    low = a.new_empty((n, n) + a.shape[1:])  # L, its lower triangle only
    diag = torch.empty_like(b)  # L_jj = sqrt(pivot_j)
    cols, pivots = low.unbind(1), diag.unbind(0)  # the views once: each costs a small pass
    entries = []  # entries[k][i]: L_ik
    for j in range(n):
        col = cols[j][j:]
        torch.index_select(a, 0, columns[j], out=col)
        if shift is not None:
            col[0].add_(shift[j])
        for k in range(j):  # a_{j:, j} - L_{j:, <j} L_{j, <j}, in place
            col.addcmul_(cols[k][j:], entries[k][j], value=-1.0)
        torch.sqrt(col[0], out=pivots[j])
        col.div_(pivots[j])
        entries.append(cols[j].unbind(0))
    ok = ((diag > 0) & torch.isfinite(diag)).all(0)
    x = b.clone()
    xs = x.unbind(0)
    for j in range(n):  # L z = b, by the columns of L
        xs[j].div_(pivots[j])
        if j < n - 1:
            x[j + 1 :].addcmul_(cols[j][j + 1 :], xs[j], value=-1.0)
    rows = low.unbind(0)
    for j in range(n - 1, -1, -1):  # L^T x = z, by the rows of L
        xs[j].div_(pivots[j])
        if j:
            x[:j].addcmul_(rows[j][:j], xs[j], value=-1.0)
    return x, ok


# ---------------------------------------------------------------------------- entries as rows
def reduce_rows(op, terms):
    """``op`` folded over a list of tensors, left to right."""
    out = terms[0]
    for t in terms[1:]:
        out = op(out, t)
    return out


def packed_index(i: int, j: int) -> int:
    """The packed index of entry ``(i, j)``, ``j <= i``, of a lower triangle (row-major)."""
    return i * (i + 1) // 2 + j


def sum_rows(terms):
    """The sum of a list of tensors, left to right."""
    return sum(terms[1:], terms[0])


def gram_rows(jac, rho=None):
    """``J^T J`` (packed lower triangle, ``(n (n + 1) / 2, B)``) and ``J^T rho`` ``(n, B)`` of
    ``J`` given as rows of entries ``(B,)`` (``None`` where an entry is zero by construction),
    ``rho`` as ``(B,)`` entries (``None``: ``J^T J`` alone, ``(packed, None)``)."""
    n = len(jac[0])

    def dot(a, b):
        return sum_rows(
            [row[a] * row[b] for row in jac if row[a] is not None and row[b] is not None]
        )

    packed = [dot(i, j) for i in range(n) for j in range(i + 1)]
    if rho is None:
        return packed, None
    grad = [
        sum_rows([row[c] * r for row, r in zip(jac, rho, strict=True) if row[c] is not None])
        for c in range(n)
    ]
    return packed, grad


def spd_solve_rows(a, b, shift):
    """``(A + diag(shift)) x = b`` by Cholesky, entry by entry: ``a`` the packed lower triangle
    as ``n (n + 1) / 2`` rows ``(B,)``, ``b`` and ``shift`` ``n`` rows; ``(x (n, B), ok (B,))``,
    ``ok`` where every pivot is finite and ``> 0`` (as
    :func:`~cdpr_fk.model.linalg.spd_solve_batch_last`)."""
    n = len(b)
    low = [[None] * n for _ in range(n)]
    pivots = []
    for j in range(n):
        d = a[packed_index(j, j)] + shift[j]
        for k in range(j):
            d = d - low[j][k] * low[j][k]
        piv = d.sqrt()
        pivots.append(piv)
        for i in range(j + 1, n):
            e = a[packed_index(i, j)]
            for k in range(j):
                e = e - low[i][k] * low[j][k]
            low[i][j] = e / piv
    ok = reduce_rows(torch.logical_and, [(d > 0) & torch.isfinite(d) for d in pivots])
    z = []
    for i in range(n):
        e = b[i]
        for k in range(i):
            e = e - low[i][k] * z[k]
        z.append(e / pivots[i])
    x = [None] * n
    for i in range(n - 1, -1, -1):
        e = z[i]
        for k in range(n - 1, i, -1):  # (the order of spd_solve_batch_last)
            e = e - low[k][i] * x[k]
        x[i] = e / pivots[i]
    return x, ok


def lu_solve_rows(a, b):
    """``A x = b`` by Gaussian elimination with partial pivoting, entry by entry: ``a`` the
    ``n x n`` entries as a list of rows of ``(B,)`` tensors, ``b`` ``n`` entries; ``(x (n
    entries), ok (B,))``, ``ok`` where every pivot is non-zero and ``x`` finite. The row
    exchanges are element-wise selections: each candidate of larger magnitude is swapped up in
    turn, so no row is gathered. In exact arithmetic this is the solution of LAPACK's
    ``getrf``/``getrs`` (:func:`torch.linalg.lu_factor_ex`, :func:`torch.linalg.lu_solve`);
    the rows below the pivot are left in another order, so a tie in a later column may pick
    another pivot, and the results agree to roundoff."""
    n = len(b)
    rows = [list(r) + [e] for r, e in zip(a, b, strict=True)]  # the augmented matrix [A | b]
    ok = None
    for j in range(n):
        for i in range(j + 1, n):  # the largest |a_ij| (the first of equals) to row j
            swap = rows[i][j].abs() > rows[j][j].abs()
            rows[j], rows[i] = (
                [torch.where(swap, u, v) for u, v in zip(rows[i], rows[j], strict=True)],
                [torch.where(swap, v, u) for u, v in zip(rows[i], rows[j], strict=True)],
            )
        piv = rows[j][j]
        good = piv != 0
        ok = good if ok is None else ok & good
        for i in range(j + 1, n):
            f = rows[i][j] / piv
            rows[i] = rows[i][: j + 1] + [
                u - f * v for u, v in zip(rows[i][j + 1 :], rows[j][j + 1 :], strict=True)
            ]
    x = [None] * n
    for i in range(n - 1, -1, -1):
        e = rows[i][n]
        for k in range(i + 1, n):
            e = e - rows[i][k] * x[k]
        x[i] = e / rows[i][i]
    ok = ok & reduce_rows(torch.logical_and, [torch.isfinite(v) for v in x])
    return x, ok
