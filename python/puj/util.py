"""Small shared helpers of the package: the float64 array type, the configuration of a
``--config`` argument, a progress bar and SIGTERM as Ctrl-C for the command line."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from ._core import Config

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


def config_from(path: os.PathLike[str] | str | None) -> Config:
    """The configuration at ``path``, or the shipped paper arm when it is None."""
    return Config.paper_arm() if path is None else Config.load(path)


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt inside the block, so the loop stops and vents."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
