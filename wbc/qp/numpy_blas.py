"""numpy's own BLAS called from numba's kernels: the products ``A @ B`` as numpy's ``matmul`` makes them, bit for bit.

numpy's wheels carry a BLAS of their own (``libscipy_openblas64_``: OpenBLAS with 64-bit integers, its symbols
``scipy_cblas_*64_``), another library than scipy's and numba's (``libscipy_openblas``, whose ``@`` in a kernel
rounds some products otherwise). A kernel's product equals numpy's only if it calls numpy's library with the
arguments numpy passes, which numpy's matmul loop (``DOUBLE_matmul``, ``numpy/_core/src/umath/matmul.c.src``)
chooses from the shapes ``(m, n) @ (n, p)`` and the strides:

- a zero among ``m, n, p``: its own loop (zeros);
- ``m = p = 1``: ``ddot``; ``n = 1`` with ``m`` or ``p`` one: its own loop; ``m = 1`` or ``p = 1`` otherwise:
  ``dgemv`` (``CblasTrans`` on the matrix as it lies in memory) where the vector has unit stride, else its own loop;
- else ``dgemm`` (row major; an operand whose rows are not contiguous but whose columns are is passed
  transposed), or ``dsyrk`` (the upper triangle, copied to the lower) for ``A @ A.T`` on the same memory.

:func:`matmul`, :func:`matvec` and :func:`dot` are those decisions, in numba. numpy's other path, an operand that
BLAS cannot read (neither its rows nor its columns contiguous), copies it first; that path is left to numpy: there
:func:`matmul` returns False, and the caller runs the numpy path. :func:`library` finds numpy's library; where it is
not a wheel's, importing this module raises ImportError (the numpy path runs).
"""

from __future__ import annotations

import ctypes
from functools import cache, partial
from pathlib import Path
from typing import Any

import llvmlite.binding
import numpy as np
import numpy.typing as npt
from numba import types
from threadpoolctl import threadpool_info

from wbc.qp.compiled import _jit

Array = npt.NDArray[np.float64]

ROW_MAJOR, COLUMN_MAJOR, NO_TRANSPOSE, TRANSPOSE, UPPER = 101, 102, 111, 112, 121
"""cblas's enumerations (``CblasRowMajor``...)"""

_SYMBOLS = ("dgemm", "dgemv", "dsyrk", "ddot")


@cache
def library() -> ctypes.CDLL | None:
    """numpy's own BLAS, where it is a wheel's ``libscipy_openblas64_`` (inside numpy's install, with the ``scipy_``
    prefixed 64-bit-integer cblas symbols); None elsewhere (a numpy built on the system's BLAS, say)."""
    home = Path(np.__file__).resolve().parent
    folders = (home, home.parent / "numpy.libs")  # (numpy's folder, where macOS's .dylibs is, and the wheel's libs)
    for info in threadpool_info():
        path = Path(info.get("filepath", "")).resolve()
        if info.get("user_api") != "blas" or not any(folder in path.parents for folder in folders):
            continue
        try:
            found = ctypes.CDLL(str(path))
        except OSError:
            return None
        return found if all(hasattr(found, _symbol(name)) for name in _SYMBOLS) else None
    return None


def _symbol(name: str) -> str:
    return f"scipy_cblas_{name}64_"


if library() is None:
    raise ImportError("numpy's own BLAS (a numpy wheel's libscipy_openblas64_) is not found: the numpy path runs")


def _external(name: str, signature: Any) -> Any:
    """``cblas_<name>`` of numpy's library as a function a kernel calls by a symbol of ours (numba caches code that
    calls a symbol, not code that holds a pointer)."""
    found = library()
    assert found is not None
    symbol = f"wbc_numpy_{name}"
    llvmlite.binding.add_symbol(symbol, ctypes.cast(getattr(found, _symbol(name)), ctypes.c_void_p).value)
    return types.ExternalFunction(symbol, signature)


_i32, _i64, _f64, _ptr = types.int32, types.int64, types.float64, types.voidptr
_dgemm = _external("dgemm", types.void(_i32, _i32, _i32, _i64, _i64, _i64, _f64, _ptr, _i64, _ptr, _i64, _f64, _ptr,
                                       _i64))
_dgemv = _external("dgemv", types.void(_i32, _i32, _i64, _i64, _f64, _ptr, _i64, _ptr, _i64, _f64, _ptr, _i64))
_dsyrk = _external("dsyrk", types.void(_i32, _i32, _i32, _i64, _i64, _f64, _ptr, _i64, _f64, _ptr, _i64))
_ddot = _external("ddot", types.float64(_i64, _ptr, _i64, _ptr, _i64))


_IN1, _IN2 = types.Array(types.float64, 1, "A", readonly=True), types.Array(types.float64, 2, "A", readonly=True)
_OUT1, _OUT2 = types.Array(types.float64, 1, "A"), types.Array(types.float64, 2, "A")
"""every function's one signature, on arrays of any layout (each compiled once, whatever its callers pass)"""


@partial(_jit, signature=types.boolean(types.int64, types.int64, types.int64, types.int64))
def _blasable(stride1: int, stride2: int, d1: int, d2: int) -> bool:
    """numpy's ``is_blasable2d`` (byte strides): the second axis contiguous, the first's unit stride at least ``d2``."""
    return stride2 == 8 and stride1 % 8 == 0 and stride1 // 8 >= d2


@partial(_jit, signature=types.int64(types.int64))
def _unit(stride: int) -> int:
    """numpy's ``blas_stride``: a positive byte stride in items, 0 where BLAS cannot take it."""
    return stride // 8 if stride > 0 and stride % 8 == 0 else 0


@partial(_jit, signature=types.float64(_IN1, _IN1))
def dot(x: Array, y: Array) -> float:
    """``x @ y`` of two vectors, as numpy's ``DOUBLE_dot``: ``ddot`` where both strides are positive multiples of
    the item (its one chunk added to 0), else the plain sum in order."""
    n = x.size
    incx, incy = _unit(x.strides[0]), _unit(y.strides[0])
    total: float = 0.0
    if incx and incy:
        total += _ddot(n, x.ctypes.data, incx, y.ctypes.data, incy)
        return total
    for i in range(n):
        total += x[i] * y[i]
    return total


@partial(_jit, signature=types.void(_IN2, _IN1, _OUT1))
def _gemv(A: Array, x: Array, y: Array) -> None:
    """numpy's ``DOUBLE_gemv``: ``y = A x`` by ``dgemv(CblasTrans)`` on ``A`` as it lies in memory (``A`` and
    ``x`` blasable, ``y`` contiguous)."""
    m, n = A.shape
    s_m, s_n = A.strides
    if _blasable(s_m, s_n, m, n):
        order, lda = COLUMN_MAJOR, s_m // 8
    else:
        order, lda = ROW_MAJOR, s_n // 8
    _dgemv(order, TRANSPOSE, n, m, 1.0, A.ctypes.data, lda, x.ctypes.data, x.strides[0] // 8, 0.0, y.ctypes.data,
           y.strides[0] // 8)


@partial(_jit, signature=types.void(_IN2, _IN2, _OUT2))
def _loop(A: Array, B: Array, C: Array) -> None:
    """numpy's ``DOUBLE_matmul_inner_noblas``: each entry summed from zero in order."""
    m, n = A.shape
    p = B.shape[1]
    for i in range(m):
        for j in range(p):
            total = 0.0
            for k in range(n):
                total += A[i, k] * B[k, j]
            C[i, j] = total


@partial(_jit, signature=types.void(_IN2, _IN1, _OUT1))
def matvec(A: Array, x: Array, y: Array) -> None:
    """``y = A @ x`` (``A (m, n)``, ``y`` a contiguous ``(m,)``) as numpy makes it (the module docstring)."""
    m, n = A.shape
    if m == 0:
        return
    if n == 0:
        y[:] = 0.0
    elif m == 1:
        y[0] = dot(A[0], x)
    elif n == 1 or not _blasable(x.strides[0], 8, n, 1) or not (
            _blasable(A.strides[0], A.strides[1], m, n) or _blasable(A.strides[1], A.strides[0], n, m)):
        for i in range(m):  # (numpy's own loop)
            total = 0.0
            for k in range(n):
                total += A[i, k] * x[k]
            y[i] = total
    else:
        _gemv(A, x, y)


@partial(_jit, signature=types.boolean(_IN2, _IN2, _OUT2))
def matmul(A: Array, B: Array, C: Array) -> bool:
    """``C = A @ B`` (``A (m, n)``, ``B (n, p)``, ``C`` a C-ordered ``(m, p)``) as numpy makes it (the module
    docstring); False, ``C`` untouched, where numpy would copy an operand BLAS cannot read (the caller's numpy
    path then makes the product)."""
    m, n = A.shape
    p = B.shape[1]
    if m == 0 or p == 0:
        return True
    if n == 0:
        C[:, :] = 0.0
        return True
    a_m, a_n = A.strides
    b_n, b_p = B.strides
    a_rows, a_columns = _blasable(a_m, a_n, m, n), _blasable(a_n, a_m, n, m)
    b_rows, b_columns = _blasable(b_n, b_p, n, p), _blasable(b_p, b_n, p, n)
    if m == 1 or n == 1 or p == 1:
        if m == 1 and p == 1:
            C[0, 0] = dot(A[0], B[:, 0])
        elif n == 1:
            _loop(A, B, C)
        elif m == 1 and (b_rows or b_columns) and _blasable(a_n, 8, n, 1):
            _gemv(B.T, A[0], C[0])
        elif p == 1 and (a_rows or a_columns) and _blasable(b_n, 8, n, 1):
            _gemv(A, B[:, 0], C[:, 0])
        else:
            _loop(A, B, C)
        return True
    if not (a_rows or a_columns) or not (b_rows or b_columns):
        return False
    transpose_a, lda = (NO_TRANSPOSE, a_m // 8) if a_rows else (TRANSPOSE, a_n // 8)
    transpose_b, ldb = (NO_TRANSPOSE, b_n // 8) if b_rows else (TRANSPOSE, b_p // 8)
    ldc = p
    if A.ctypes.data == B.ctypes.data and m == p and a_m == b_p and a_n == b_n and transpose_a != transpose_b:
        _dsyrk(ROW_MAJOR, UPPER, transpose_a, p, n, 1.0, A.ctypes.data, lda if transpose_a == NO_TRANSPOSE else ldb,
               0.0, C.ctypes.data, ldc)
        for i in range(p):
            for j in range(i + 1, p):
                C[j, i] = C[i, j]
    else:
        _dgemm(ROW_MAJOR, transpose_a, transpose_b, m, p, n, 1.0, A.ctypes.data, lda, B.ctypes.data, ldb, 0.0,
               C.ctypes.data, ldc)
    return True
