"""Progress on a terminal: the one home of swreg's progress display (standard library only).

- :class:`TerminalProgress`: ``swreg: <phase> (12.3 s)`` on stderr for long runs, a ``progress(phase,
  elapsed)`` callback for :func:`cosim.workflows.reproduce`, ``synthesize``, ``check_solvability`` and
  ``verify``;
- :func:`draw_line` and :func:`clear_line`: the terminal line every display draws (``\\r``, erase, text);
- :func:`bar_text`: ``label [#####    ]  42% (420/1000 runs)``, the text of a progress bar;
- :func:`phase_reporter`: turns a ``progress`` argument (a callable or not) into ``report(phase)``.

(:class:`regulator_fmu.runtime.Progress` is the design layer's own callback helper.)
"""

import sys
import threading
import time

__all__ = ["TerminalProgress", "bar_text", "clear_line", "draw_line", "phase_reporter"]


def draw_line(stream, text):
    """Replace the current terminal line of ``stream`` by ``text`` (no newline)."""
    stream.write(f"\r\x1b[K{text}")
    stream.flush()


def clear_line(stream):
    """Erase the current terminal line of ``stream``."""
    stream.write("\r\x1b[K")
    stream.flush()


def bar_text(label, done, total, unit="", width=25):
    """``label [######   ]  42% (420/1000 unit)``: the text of a progress bar."""
    pct = int(100 * done / total) if total else 100
    filled = width * pct // 100
    return f"{label} [{'#' * filled:<{width}}] {pct:3d}% ({done}/{total}{' ' + unit if unit else ''})"


def phase_reporter(progress):
    """A function ``report(phase)`` that calls ``progress(phase, elapsed_seconds)`` when it is callable."""
    start = time.monotonic()

    def report(phase):
        if callable(progress):
            progress(phase, time.monotonic() - start)

    return report


class TerminalProgress:
    """Draws ``swreg: <phase> (12.3 s)`` on a terminal for long runs; the ``progress`` callback of reproduce.

    Nothing is drawn unless ``stream`` is a terminal, nor before ``delay``
    seconds have passed since the start; while drawing, a background thread
    refreshes the elapsed time every ``interval`` seconds.  The line is
    cleared at the end.

    Parameters
    ----------
    stream : file, optional
        Where to draw (``sys.stderr``).
    delay, interval : float
        Seconds before the first line, and between refreshes.
    clock : callable
        Returns seconds (``time.monotonic``); replaceable for tests.
    """

    def __init__(self, stream=None, delay=2.0, interval=0.5, clock=time.monotonic):
        self.stream = sys.stderr if stream is None else stream
        self.delay, self.interval, self.clock = delay, interval, clock
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = clock()
        self.phase = "starting"
        self.drawn = False
        self._stop = threading.Event()
        self._thread = None
        self._lock = threading.Lock()

    def __call__(self, phase, elapsed=None):
        self.phase = phase
        self.draw()

    def draw(self):
        """Redraw the line (only on a terminal, after ``delay``)."""
        if not self.enabled:
            return
        elapsed = self.clock() - self.start
        if elapsed < self.delay:
            return
        with self._lock:
            draw_line(self.stream, f"swreg: {self.phase} ({elapsed:.1f} s)")
            self.drawn = True

    def _run(self):
        while not self._stop.wait(self.interval):
            self.draw()

    def __enter__(self):
        if self.enabled:
            self._thread = threading.Thread(target=self._run, name="swreg-progress", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self.drawn:
            with self._lock:
                clear_line(self.stream)
        return False
