"""Running the ``luiviton`` CLI of an SDK environment from Blender, without importing the SDK.

Pure Python (no ``bpy``): the add-on builds a command line, starts it in a subprocess with
``--progress json`` and reads one JSON event per stdout line (the SDK's
``schemas/progress_event.schema.json``): ``stage`` / ``frames`` events drive the progress
display, the last line is ``done`` (with the result manifest) or ``error`` (one line for a
Blender report).
"""
from __future__ import annotations

import json
import os
import subprocess
import tempfile
from collections.abc import Callable


class CLIError(Exception):
    """The CLI failed; ``str(err)`` is one line fit for a Blender report."""


def dress_command(cli: str, garments: list, character: str, out_dir: str, *, resize: float | None = None,
                  quality: str = "standard", frames: int = 30, static_frames: int = 10,
                  correspondence: str = "auto", material: str = "", extra: list | None = None) -> list:
    """argv of ``luiviton dress`` (or ``resize`` when ``resize`` is a size factor)."""
    cmd = [cli, "resize" if resize is not None else "dress", *garments, character, "-o", out_dir,
           "--progress", "json", "--quality", quality, "--frames", str(int(frames)),
           "--static-frames", str(int(static_frames)), "--correspondence", correspondence,
           "--format", "obj", "--format", "glb"]
    if resize is not None:
        cmd += ["--size", f"{float(resize):.4f}"]
    if material:
        cmd += ["--material", material]
    return cmd + list(extra or [])


def progress_text(ev: dict) -> str | None:
    """A short status line for an event (None for events that change nothing visible)."""
    if ev.get("event") == "stage":
        return f"LUIVITON: {ev['stage']} {ev['status']}"
    if ev.get("event") == "frames":
        eta = "" if ev.get("eta_s") is None else f", ETA {ev['eta_s']:.0f} s"
        return f"LUIVITON: {ev['stage']} {100 * ev['fraction']:.0f} % (frame {ev['frame']}/{ev['n_frames']}{eta})"
    return None


def run_cli(cmd: list, on_event: Callable[[dict], None] | None = None, env: dict | None = None,
            cancelled: Callable[[], bool] | None = None) -> dict:
    """Run ``cmd`` and return the ``done`` event's result; raise CLIError with the CLI's own
    one-line message otherwise. ``cancelled()`` is polled per line: True stops the process."""
    if not cmd or not os.path.isfile(cmd[0]) or not os.access(cmd[0], os.X_OK):
        raise CLIError(f"LUIVITON CLI not found or not executable: {cmd[0] if cmd else ''} "
                       "(set it in the add-on preferences, e.g. <sdk>/.venv/bin/luiviton)")
    with tempfile.TemporaryFile("w+") as err:
        try:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL, text=True,
                                    env=env, bufsize=1)
        except OSError as e:
            raise CLIError(f"cannot start {cmd[0]}: {e}") from None
        last = None
        for line in proc.stdout:
            line = line.strip()
            if not line.startswith("{"):
                continue
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            last = ev
            if on_event is not None:
                on_event(ev)
            if cancelled is not None and cancelled():
                proc.terminate()
                proc.wait()
                raise CLIError("cancelled")
        code = proc.wait()
        err.seek(0)
        tail = [ln for ln in err.read().splitlines() if ln.strip()]
    if last is not None and last.get("event") == "done":
        return last["result"]
    if last is not None and last.get("event") == "error":
        raise CLIError(f"{last.get('error', 'error')}: {last.get('message', '')}")
    raise CLIError(f"luiviton exited with status {code}" + (f": {tail[-1]}" if tail else ""))
