"""Where numba's kernels are looked up (:mod:`wbc.qp.compiled`, and :mod:`wbc.qp.compiled_floating`, which calls
numpy's own BLAS): one cached look-up for every module that runs one (the direct tick, the joint limits' bounds,
the exact solve's minimum-norm solves, the floating base's assembly), so that ``WBC_NUMBA`` is read once and a test
can clear it in one place (:func:`forget`); and the empty operands those kernels are given where a tick has none
(:data:`NONE`, :data:`NO_ROWS`, :data:`NO_ENDS`, :data:`NO_JOINT_LIMITS`)."""

from __future__ import annotations

import importlib
import importlib.util
import os
import warnings
from functools import cache
from typing import Any

import numpy as np
import numpy.typing as npt


@cache
def compiled_module() -> Any:
    """:mod:`wbc.qp.compiled` (numba's kernels), where numba is installed and the environment variable ``WBC_NUMBA``
    is not ``0``; else None (the numpy path). Imported, and compiled or loaded from numba's cache, on the first call
    (a controller makes it: its ticks do not wait). A numba that is installed but cannot compile it (a numba too
    old or too new for this numpy, say) is warned of once, and the numpy path runs."""
    if os.environ.get("WBC_NUMBA", "1") == "0" or importlib.util.find_spec("numba") is None:
        return None
    try:
        return importlib.import_module("wbc.qp.compiled")
    except Exception as exc:  # numba's own errors (ImportError, its TypingError...): the numpy path is the same tick
        warnings.warn(f"wbc: numba is installed but the compiled tick could not be made ({type(exc).__name__}: "
                      f"{exc}); the numpy path runs (WBC_NUMBA=0 silences this)", RuntimeWarning, stacklevel=2)
        return None


@cache
def floating_kernels() -> Any:
    """:mod:`wbc.qp.compiled_floating` (the floating base's kernels), where :func:`compiled_module` is and numpy's
    own BLAS is found (:func:`wbc.qp.numpy_blas.library`: a numpy wheel's); else None (the numpy path, the same
    floats)."""
    if compiled_module() is None:
        return None
    try:
        return importlib.import_module("wbc.qp.compiled_floating")
    except ImportError:  # numpy's BLAS is not a wheel's (wbc.qp.numpy_blas): nothing to warn of
        return None
    except Exception as exc:  # as compiled_module's
        warnings.warn(f"wbc: the floating base's compiled assembly could not be made ({type(exc).__name__}: {exc}); "
                      "the numpy path runs (WBC_NUMBA=0 silences this)", RuntimeWarning, stacklevel=2)
        return None


def forget() -> None:
    """Drop the looked-up kernels, so that the next look-up reads ``WBC_NUMBA`` and imports anew (for tests)."""
    compiled_module.cache_clear()
    floating_kernels.cache_clear()


NONE: npt.NDArray[np.float64] = np.zeros(0)
"""an empty float vector (read only): a kernel's operand that a tick does not have (no torque limits, no norms
known yet)"""
NONE.flags.writeable = False
NO_ROWS: npt.NDArray[np.float64] = np.zeros((0, 0))
"""an empty float matrix (read only): a kernel's matrix operand that a tick does not have"""
NO_ROWS.flags.writeable = False
NO_ENDS: npt.NDArray[np.int64] = np.zeros(0, dtype=np.int64)
"""no level ends (read only): :func:`wbc.qp.compiled.direct_tick`'s levels handed over as they are"""
NO_ENDS.flags.writeable = False
NO_JOINT_LIMITS = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), NONE, NONE, NONE, NONE)
"""no joint limits, as the kernels read them (:attr:`wbc.joint_limits.JointLimits.arrays`' empty form)"""
