"""What the register stage's searches share: the prepared clouds and the step timer.

Both the seeded search (``pipeline``) and the global one (``global_``) take a
:class:`Prepared` scene and record their steps' seconds in a :class:`Timer`; they live
here so neither search module imports the other.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TypeVar

from hgcli.frames import F64
from hgcli.registration.sampling import Cloud

T = TypeVar("T")


class Timer:
    """Seconds per named step, accumulated."""

    def __init__(self) -> None:
        self.times: dict[str, float] = {}

    @contextmanager
    def step(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - start

    def run(self, name: str, fn: Callable[[], T]) -> T:
        with self.step(name):
            return fn()


@dataclass(frozen=True)
class Prepared:
    """The cleaned scene (with normals), the model cloud and the crop that made them.

    ``spacing`` is the scene's typical point spacing (m, median nearest-neighbour distance):
    with the paper's ``small`` density it is centimetres, and gates scale with it.
    """

    scene: Cloud
    model: Cloud
    center: F64
    radius: float
    floor: F64 | None
    spacing: float
