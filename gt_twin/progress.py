"""Progress bars for long runs: tqdm on stderr, the same rule for every command.

A bar shows only when stderr is a terminal, and not with ``--json`` while stdout is piped
(the output is being consumed by a program): :func:`enabled`. Commands call
:func:`set_json` once (``gt_twin.cli`` does it for ``--json``), then use :func:`bar` for a
counted loop or :class:`ProgressExecutor` around an executor whose ``map`` results should
tick a bar. Without tqdm (it is a dependency, so only in a broken install) bars are no-ops.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, Future
from typing import Any

_JSON = False


def set_json(on: bool) -> None:
    """Record that the command prints JSON on stdout (bars then need a terminal stdout)."""
    global _JSON
    _JSON = bool(on)


def enabled() -> bool:
    """True when a bar should be drawn: stderr a terminal, and not --json into a pipe."""
    try:
        if not sys.stderr.isatty():
            return False
        return not (_JSON and not sys.stdout.isatty())
    except (AttributeError, ValueError):  # closed or replaced streams
        return False


class _NoBar:
    """The interface of a tqdm bar that draws nothing."""

    n = 0
    total = None

    def update(self, k: int = 1) -> None:
        self.n += k

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def set_postfix(self, *args: Any, **kwargs: Any) -> None:
        pass

    def set_description(self, desc: str = "", refresh: bool = True) -> None:
        pass

    def write(self, s: str) -> None:
        print(s, file=sys.stderr, flush=True)

    def close(self) -> None:
        pass

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def bar(total: int | None = None, desc: str = "", unit: str = "it") -> Any:
    """A tqdm bar on stderr (``leave=False``), or one that draws nothing (see :func:`enabled`).

    Use as a context manager; ``bar.update()`` per finished item, ``bar.write(line)`` for a
    line that must not break the bar (it goes to stderr in both cases).
    """
    if not enabled():
        b = _NoBar()
        b.total = total
        return b
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is an install requirement
        return _NoBar()
    # a terminal that reports a 0 x 0 size (some ptys) would hide tqdm's bar
    size = shutil.get_terminal_size((100, 24))
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
                ncols=min(size.columns, 120), nrows=size.lines)


def iterate(items: Iterable[Any], total: int | None = None, desc: str = "",
            unit: str = "it") -> Iterator[Any]:
    """Yield ``items`` ticking a bar (see :func:`bar`)."""
    with bar(total if total is not None else _len(items), desc, unit) as b:
        for x in items:
            yield x
            b.update(1)


def _len(items: Iterable[Any]) -> int | None:
    try:
        return len(items)  # type: ignore[arg-type]
    except TypeError:
        return None


class _Serial(Executor):
    """An executor that runs each call in the caller's process, lazily in ``map``."""

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> Future:
        f: Future = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed back through the future
            f.set_exception(exc)
        return f

    def map(self, fn: Callable, *iterables: Iterable, timeout: float | None = None,
            chunksize: int = 1) -> Iterator:
        return (fn(*a) for a in zip(*iterables, strict=False))


class ProgressExecutor(Executor):
    """Wraps ``inner`` (or runs serially when None) and ticks a bar per ``map`` result.

    ``label(item)`` (optional) names what finished, shown after the bar.
    """

    def __init__(self, inner: Executor | None, desc: str, unit: str = "it",
                 label: Callable[[Any], str] | None = None) -> None:
        self.inner = inner if inner is not None else _Serial()
        self.desc, self.unit, self.label = desc, unit, label

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> Future:
        return self.inner.submit(fn, *args, **kwargs)

    def map(self, fn: Callable, *iterables: Iterable, timeout: float | None = None,
            chunksize: int = 1) -> Iterator:
        items = list(zip(*iterables, strict=False))
        results = self.inner.map(fn, *zip(*items, strict=False), timeout=timeout,
                                 chunksize=chunksize) if items else iter(())
        with bar(len(items), self.desc, self.unit) as b:
            for k, r in enumerate(results):
                if self.label is not None:
                    b.set_postfix_str(self.label(items[k][0] if len(items[k]) == 1
                                                 else items[k]))
                b.update(1)
                yield r

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self.inner.shutdown(wait=wait, cancel_futures=cancel_futures)
