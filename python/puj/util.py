"""Small shared helpers of the package: the float64 array type and a progress bar."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

T = TypeVar("T")
F64 = NDArray[np.float64]


def progress(items: Iterable[T], total: int, label: str) -> Iterator[T]:
    """Yields ``items`` while drawing a one-line progress bar on stderr."""
    from tqdm import tqdm

    yield from tqdm(
        items,
        total=total,
        desc=label,
        unit="step",
        leave=True,
        file=sys.stderr,
        dynamic_ncols=True,
        mininterval=0.2,
    )
