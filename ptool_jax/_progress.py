"""Progress bars for long batch jobs (tqdm on stderr, or nothing)."""

from __future__ import annotations

import sys
from typing import Iterable, Iterator, TypeVar

__all__ = ["progress_bar"]

T = TypeVar("T")


def progress_bar(
    it: Iterable[T], *, total: int | None = None, enabled: bool = True, desc: str = "", unit: str = "it", step: int = 1
) -> Iterator[T]:
    """Yield from ``it``; when ``enabled``, show a tqdm bar advancing ``step`` units per item."""
    if not enabled:
        yield from it
        return
    from tqdm.auto import tqdm

    with tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True) as bar:
        for x in it:
            yield x
            bar.update(min(step, bar.total - bar.n) if bar.total else step)
