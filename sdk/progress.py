"""Progress events of a dressing run, and the reporters that show them.

The pipeline reports through a :class:`Progress`, which turns calls into plain JSON-able event
dicts (``schemas/progress_event.schema.json``) and hands each to a callback:

    {"v": 1, "event": "stage",  "t": 0.4, "stage": "garment_corr", "status": "running"}
    {"v": 1, "event": "stage",  "t": 1.9, "stage": "garment_corr", "status": "done", "seconds": 1.5}
    {"v": 1, "event": "frames", "t": 9.1, "stage": "cloth", "frame": 12, "n_frames": 40,
     "fraction": 0.3, "eta_s": 16.2}

``status`` is one of running / done / cached (loaded from the disk cache) / reused (from an
earlier run in this process). The CLI adds ``start``, ``done`` (with the result manifest) and
``error`` events. ``t`` is seconds since the Progress was made; ``eta_s`` extrapolates the
frames' mean rate (None before the first frame).

Reporters (callbacks): :class:`BarReporter` (a one-line bar on a terminal: stage, % of the
cloth frames, ETA), :class:`LineReporter` (one plain line per stage and per 10 % of frames,
for logs), :class:`JSONReporter` (one JSON object per line, for tools such as the Blender
add-on). :func:`reporter` picks one by name.
"""
from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable

SCHEMA_VERSION = 1
STATUSES = ("running", "done", "cached", "reused")

Callback = Callable[[dict], None]


class Progress:
    """Turns stage and frame progress into events for ``callback`` (None: report nothing)."""

    def __init__(self, callback: Callback | None = None, clock=time.perf_counter):
        self.callback = callback
        self.clock = clock
        self.t0 = clock()
        self._frames_t0: dict = {}

    def emit(self, event: str, **fields) -> None:
        if self.callback is not None:
            self.callback({"v": SCHEMA_VERSION, "event": event, "t": round(self.clock() - self.t0, 3), **fields})

    def stage(self, name: str, status: str, seconds: float | None = None) -> None:
        fields = {"stage": name, "status": status}
        if seconds is not None:
            fields["seconds"] = round(float(seconds), 3)
        self.emit("stage", **fields)

    def frames(self, name: str, frame: int, n_frames: int) -> None:
        """``frame`` of ``n_frames`` done (1-based count) in stage ``name``."""
        now = self.clock()
        t0 = self._frames_t0.setdefault(name, (now, frame))
        done_here = frame - t0[1]
        eta = None
        if done_here > 0:
            eta = round((now - t0[0]) / done_here * (n_frames - frame), 1)
        self.emit("frames", stage=name, frame=int(frame), n_frames=int(n_frames),
                  fraction=round(frame / max(n_frames, 1), 4), eta_s=eta)

    def frame_callback(self, name: str = "cloth") -> Callable[[int, int], None]:
        """A ``progress(frame, n_frames)`` function for the cloth solver."""
        return lambda frame, n_frames: self.frames(name, frame, n_frames)


def _fmt_s(s) -> str:
    if s is None:
        return "--:--"
    s = int(round(s))
    return f"{s // 60:02d}:{s % 60:02d}"


class LineReporter:
    """Plain lines (logs, pipes): one per stage event and per 10 % of frames."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self._last_decile: dict = {}

    def __call__(self, ev: dict) -> None:
        if ev["event"] == "stage":
            extra = f" in {ev['seconds']:.1f} s" if ev["status"] == "done" and "seconds" in ev else ""
            self._print(f"{ev['stage']:<18s} {ev['status']}{extra}")
        elif ev["event"] == "frames":
            dec = int(10 * ev["fraction"])
            if dec > self._last_decile.get(ev["stage"], -1):
                self._last_decile[ev["stage"]] = dec
                self._print(f"{ev['stage']:<18s} frame {ev['frame']}/{ev['n_frames']} "
                            f"({100 * ev['fraction']:.0f} %, ETA {_fmt_s(ev['eta_s'])})")

    def _print(self, text: str) -> None:
        print(f"[luiviton] {text}", file=self.stream, flush=True)


class BarReporter:
    """A terminal bar redrawn in place: ``cloth  [#####.....]  52 %  frame 21/40  ETA 00:09``."""

    WIDTH = 24

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self._open = False

    def __call__(self, ev: dict) -> None:
        if ev["event"] == "stage":
            if ev["status"] == "running":
                self._draw(f"{ev['stage']:<14s} running ...")
            else:
                extra = f" {ev['seconds']:6.1f} s" if ev["status"] == "done" and "seconds" in ev else ""
                self._draw(f"{ev['stage']:<14s} {ev['status']}{extra}", end=True)
        elif ev["event"] == "frames":
            n = int(self.WIDTH * ev["fraction"])
            self._draw(f"{ev['stage']:<14s} [{'#' * n}{'.' * (self.WIDTH - n)}] {100 * ev['fraction']:3.0f} %  "
                       f"frame {ev['frame']}/{ev['n_frames']}  ETA {_fmt_s(ev['eta_s'])}")

    def _draw(self, text: str, end: bool = False) -> None:
        self.stream.write("\r\x1b[2K" + text + ("\n" if end else ""))
        self.stream.flush()
        self._open = not end


class JSONReporter:
    """One JSON object per line (``--progress json``): what tools and plugins read."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stdout

    def __call__(self, ev: dict) -> None:
        self.stream.write(json.dumps(ev, separators=(",", ":")) + "\n")
        self.stream.flush()


MODES = ("auto", "bar", "plain", "json", "none")


def reporter(mode: str = "auto", stream=None) -> Callback | None:
    """The callback for a mode: auto (a bar on a terminal, plain lines otherwise), bar, plain,
    json (to stdout unless ``stream``), none."""
    if mode == "none":
        return None
    if mode == "json":
        return JSONReporter(stream)
    stream = stream or sys.stderr
    if mode == "bar" or (mode == "auto" and getattr(stream, "isatty", lambda: False)()):
        return BarReporter(stream)
    return LineReporter(stream)


def as_progress(progress, quiet: bool = False) -> Progress:
    """A :class:`Progress` from what an API caller passed: a Progress, a callback, or None
    (the default reporter on stderr unless ``quiet``)."""
    if isinstance(progress, Progress):
        return progress
    if progress is not None:
        return Progress(progress)
    return Progress(None if quiet else reporter("auto"))
