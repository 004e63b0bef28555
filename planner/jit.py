"""How the planner's numba kernels are compiled, and the array types they take.

Every kernel is compiled with the same options: cached on disk (numba keys the cache on the kernel's own
source file), without the GIL, and with numpy's error model (division by zero gives inf or nan, as the
kernels expect, instead of raising). The decorators keep the kernel's own signature for type checkers: a
call to a kernel is checked against its annotations, which numba itself ignores.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import numpy.typing as npt
from numba import njit

if TYPE_CHECKING:
    from numba.core.dispatcher import Dispatcher

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

F = TypeVar("F", bound=Callable[..., object])


def kernel(fn: F) -> Dispatcher[F]:
    """Compile `fn` as a planner kernel."""
    return njit(cache=True, nogil=True, error_model="numpy")(fn)


def parallel_kernel(fn: F) -> Dispatcher[F]:
    """Compile `fn` as a planner kernel whose `prange` loops run in parallel."""
    return njit(cache=True, nogil=True, error_model="numpy", parallel=True)(fn)
