"""Progress of long work on stderr: a bar with rate and ETA on a terminal, plain lines otherwise.

Every command that works for long (ingest, localize, simulate, nightly, export) reports through
the one process-wide :func:`board`: ``board().task(label, total=..., unit=...)`` gives a
:class:`ProgressTask` that is updated with counts, and ``board().say(message)`` prints a line.

- On a terminal (stderr is a tty), tasks are drawn as bars by `rich <https://github.com/Textualize/rich>`_
  (count, rate, elapsed and remaining time); lines said meanwhile appear above the bars, and a
  finished task leaves one summary line.
- Otherwise (a pipe, a log file, a test), each task prints a plain line at most every
  ``every_s`` seconds (and every ``every_n`` units when given), and one when it finishes (its
  summary, or the last count): ``label: done/total[ unit (rate/s)]``, or
  ``label: done[ unit] (rate/s)`` while the total is unknown. These are the lines scripts and
  logs have always seen (``localize P-1: 35/183``).

Results never go through here: they go to stdout, and the live display is told not to capture
stdout (rich would otherwise print stdout's writes through its stderr console).

Why rich rather than tqdm: several tasks at once (the nightly run's passes with each pass's
localization) share one live display in rich, lines printed meanwhile go above the bars instead of
tearing them, and ``force_terminal`` lets a test draw the bar without a terminal; tqdm stacks bars
by hand (``position=``) and prints ``\\r`` updates into pipes unless disabled.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import IO, Any

#: Seconds between plain lines of one task.
PLAIN_EVERY_S = 2.0


class ProgressTask:
    """One piece of long work. Call ``update(done, total)`` (or the task itself, which makes it a
    localizer's ``progress(done, total)`` callable), then :meth:`finish`."""

    def __init__(
        self,
        board: ProgressBoard,
        label: str,
        total: int | None,
        unit: str,
        every_n: int | None,
        lines: bool,
    ) -> None:
        self.board, self.label, self.total, self.unit = board, label, total, unit
        self.every_n, self.lines = every_n, lines
        self.done = 0
        self.started = board.clock()
        self.finished = False
        self._last_line_t = self.started
        self._next_n = every_n
        self._bar_id: Any = None
        self._updated = False
        self._last_line_done: int | None = None
        #: a word on the whole beside the count (``3/12 shards, ETA 40 s``), set by ``update``
        self.note: str | None = None

    def __call__(self, done: int, total: int | None = None) -> None:
        self.update(done, total)

    def update(self, done: int, total: int | None = None, note: str | None = None) -> None:
        """``done`` units so far (of ``total``, when it is given or known); ``note`` replaces the
        task's note."""
        restarted = done < self.done
        self._updated = True
        if note is not None:
            self.note = note
        self.done = int(done)
        if total is not None:
            self.total = int(total)
        if restarted:  # the next stage of the work counts from zero again (auto's next plugin)
            self.started = self._last_line_t = self.board.clock()
            self._next_n = self.every_n
        self.board._update(self, restarted)

    def advance(self, n: int = 1) -> None:
        self.update(self.done + n)

    def rate(self) -> float:
        """Units per second since the task (or its current stage) started."""
        return self.done / max(self.board.clock() - self.started, 1e-9)

    def plain_line(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        note = f", {self.note}" if self.note else ""
        if self.total is not None:
            text = f"{self.label}: {self.done}/{self.total}{unit}"
            return f"{text} ({self.rate():,.0f}/s){note}" if self.unit else text + note
        return f"{self.label}: {self.done:,}{unit} ({self.rate():,.0f}/s){note}"

    def _line_due(self, now: float) -> bool:
        if now - self._last_line_t >= self.board.every_s:
            return True
        return self._next_n is not None and self.done >= self._next_n

    def _printed(self, now: float) -> None:
        self._last_line_t = now
        if self.every_n is not None:
            self._next_n = self.done + self.every_n

    def finish(self, message: str | None = None) -> None:
        """The work is done: ``message`` is its summary line (default: the last count), which on a
        terminal replaces the bar."""
        if not self.finished:
            self.finished = True
            summary = message
            if (
                summary is None
                and self._updated
                and (self.board.is_terminal() or self._last_line_done != self.done)
            ):
                summary = self.final_line()  # unless the last periodic line said it already
            self.board._finish(self, summary)

    def abandon(self) -> None:
        """The work stopped short (an error follows): the bar goes, and no summary is printed."""
        if not self.finished:
            self.finished = True
            self.board._finish(self, None)

    def final_line(self) -> str:
        if not self.board.is_terminal() or self.total is not None:
            return self.plain_line()
        elapsed = self.board.clock() - self.started
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.label}: {self.done:,}{unit} in {elapsed:.1f} s"

    def __enter__(self) -> ProgressTask:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.finish()
        else:
            self.abandon()


class ProgressBoard:
    """Where a process's progress goes: ``stream`` (default: ``sys.stderr`` at the time of writing).

    ``terminal`` forces the bar (True) or plain lines (False); by default the bar is drawn when the
    stream is a tty.
    """

    def __init__(
        self,
        stream: IO[str] | None = None,
        *,
        terminal: bool | None = None,
        every_s: float = PLAIN_EVERY_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._stream, self._terminal = stream, terminal
        self.every_s, self.clock = every_s, clock
        self._lock = threading.RLock()
        self._live: Any = None  # the rich Progress while a bar is drawn
        self._open: list[ProgressTask] = []

    @property
    def stream(self) -> IO[str]:
        return self._stream if self._stream is not None else sys.stderr

    def is_terminal(self) -> bool:
        if self._terminal is not None:
            return self._terminal
        isatty = getattr(self.stream, "isatty", None)
        return bool(isatty and isatty())

    def task(
        self,
        label: str,
        *,
        total: int | None = None,
        unit: str = "",
        every_n: int | None = None,
        lines: bool = True,
    ) -> ProgressTask:
        """Start a task. ``lines=False``: a bar on a terminal, nothing otherwise (for an outer task
        whose steps already say a line each)."""
        task = ProgressTask(self, label, total, unit, every_n, lines)
        with self._lock:
            self._open.append(task)
            if self.is_terminal():
                live = self._start_live()
                task._bar_id = live.add_task(label, total=total, unit=unit)
        return task

    def say(self, message: str) -> None:
        """One line on the stream (above the bars while they are drawn)."""
        with self._lock:
            if self._live is not None:
                self._live.console.print(message, markup=False, highlight=False, soft_wrap=True)
            else:
                print(message, file=self.stream, flush=True)

    def _update(self, task: ProgressTask, restarted: bool) -> None:
        with self._lock:
            if task._bar_id is not None and self._live is not None:
                if restarted:
                    self._live.reset(task._bar_id, total=task.total, completed=task.done)
                else:
                    self._live.update(task._bar_id, total=task.total, completed=task.done)
                if task.note:
                    self._live.update(task._bar_id, description=f"{task.label} ({task.note})")
                return
            now = self.clock()
            if task.lines and task._line_due(now):
                task._printed(now)
                task._last_line_done = task.done
                print(task.plain_line(), file=self.stream, flush=True)

    def _finish(self, task: ProgressTask, message: str | None) -> None:
        with self._lock:
            if task in self._open:
                self._open.remove(task)
            if task._bar_id is not None and self._live is not None:
                self._live.remove_task(task._bar_id)
                if message is not None:
                    self._live.console.print(message, markup=False, highlight=False, soft_wrap=True)
                if not self._open:
                    self._live.stop()
                    self._live = None
            elif message is not None and task.lines:
                print(message, file=self.stream, flush=True)

    def _start_live(self) -> Any:
        if self._live is None:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            console = Console(file=self.stream, force_terminal=True)
            count, rate = _rich_columns()
            self._live = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                count,
                rate,
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=console,
                redirect_stdout=False,  # stdout carries the results
                redirect_stderr=True,  # warnings printed meanwhile go above the bars
                refresh_per_second=5,
            )
            self._live.start()
        return self._live

    def refresh(self) -> None:
        """Draw the bars now (rich redraws them a few times a second on its own)."""
        with self._lock:
            if self._live is not None:
                self._live.refresh()

    def close(self) -> None:
        """Stop drawing (whatever tasks are still open stay unfinished)."""
        with self._lock:
            self._open.clear()
            if self._live is not None:
                self._live.stop()
                self._live = None


def _rich_columns() -> tuple[Any, Any]:
    """The count (``done/total unit``) and rate (``n/s``) columns; rich is imported only for a bar."""
    from rich.progress import ProgressColumn
    from rich.text import Text

    class CountColumn(ProgressColumn):
        def render(self, task: Any) -> Text:
            unit = f" {task.fields.get('unit')}" if task.fields.get("unit") else ""
            done = int(task.completed)
            text = f"{done:,}/{int(task.total):,}{unit}" if task.total is not None else f"{done:,}{unit}"
            return Text(text, style="progress.download")

    class RateColumn(ProgressColumn):
        def render(self, task: Any) -> Text:
            speed = task.finished_speed or task.speed
            if speed is None or speed < 0:
                return Text("-/s", style="progress.data.speed")
            return Text(f"{speed:,.0f}/s", style="progress.data.speed")

    return CountColumn(), RateColumn()


_BOARD: ProgressBoard | None = None


def board() -> ProgressBoard:
    """The process's progress board, on stderr."""
    global _BOARD
    if _BOARD is None:
        _BOARD = ProgressBoard()
    return _BOARD
