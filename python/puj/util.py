"""Small shared helpers of the package: the float64 array type, the configuration of a
``--config`` argument, a progress bar, and Ctrl-C/SIGTERM that interrupt once."""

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
def interrupt_once() -> Iterator[None]:
    """Inside the block the first SIGINT (Ctrl-C) or SIGTERM raises ``KeyboardInterrupt``, so
    that a loop stops and vents. From then on both are ignored, also after the block: the
    program is on its way out, and a second Ctrl-C must not cut short the venting or the report
    after it. Without a signal the previous handlers are restored."""
    signals = (signal.SIGINT, signal.SIGTERM)
    interrupted = False

    def first(signum: int, frame: Any) -> None:
        nonlocal interrupted
        interrupted = True
        for s in signals:
            signal.signal(s, signal.SIG_IGN)
        raise KeyboardInterrupt

    try:
        previous = {s: signal.signal(s, first) for s in signals}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        if not interrupted:
            for s, handler in previous.items():
                signal.signal(s, handler)
