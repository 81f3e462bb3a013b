"""The process's BLAS threads: one, for a controller's tick.

A tick's matrices are small (tens of rows): OpenBLAS gains nothing from its worker threads on them, and on
a loaded machine waking those threads costs milliseconds. Measured on this project's 2-core VM under load,
3000 panda ticks: p99 16-8 ms with OpenBLAS's default two threads against 4-0.4 ms with one, medians equal.
:class:`wbc.Controller` sets one thread when it is built (``blas_threads=None`` leaves the setting alone).
The setting is the process's (numpy's and scipy's OpenBLAS alike), through ``threadpoolctl``.
"""

from __future__ import annotations

from threadpoolctl import threadpool_info, threadpool_limits

from wbc.errors import check_integer


def limit_blas_threads(threads: int) -> None:
    """Let every BLAS library loaded in this process use at most ``threads`` threads (>= 1), until changed."""
    threadpool_limits(limits=check_integer("blas_threads", threads, minimum=1), user_api="blas")


def blas_threads() -> list[int]:
    """The thread count of every BLAS library loaded in this process."""
    return [int(info["num_threads"]) for info in threadpool_info() if info["user_api"] == "blas"]
