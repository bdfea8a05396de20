"""Progress events and their reporters (bar on a TTY, plain lines, JSON lines)."""
import io
import json

from sdk.progress import BarReporter, JSONReporter, LineReporter, Progress, reporter
from sdk.schemas import validate


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _drive(callback):
    """A cloth stage of 20 frames at 0.5 s per frame, after a cached stage."""
    clock = Clock()
    p = Progress(callback, clock=clock)
    p.stage("garment_corr", "cached")
    p.stage("cloth", "running")
    for k in range(1, 21):
        clock.t += 0.5
        p.frames("cloth", k, 20)
    p.stage("cloth", "done", 10.0)
    return p


def test_events_follow_the_schema_and_eta_extrapolates():
    events = []
    _drive(events.append)
    for ev in events:
        validate(ev, "progress_event.schema.json", "event")
    frames = [e for e in events if e["event"] == "frames"]
    assert len(frames) == 20 and frames[-1]["fraction"] == 1.0
    # after frame 11 (10 frames in 5 s since the first report) 9 frames are left: 4.5 s
    assert frames[0]["eta_s"] is None and frames[10]["eta_s"] == 4.5 and frames[-1]["eta_s"] == 0.0


def test_bar_redraws_one_line_with_percent_and_eta():
    s = io.StringIO()
    _drive(BarReporter(s))
    text = s.getvalue()
    assert "\r" in text and "cloth" in text and " 50 %" in text and "frame 10/20" in text and "ETA 00:05" in text
    assert text.endswith("cloth          done   10.0 s\n")


def test_plain_lines_one_per_stage_and_per_tenth_of_the_frames():
    s = io.StringIO()
    _drive(LineReporter(s))
    lines = s.getvalue().splitlines()
    assert all(ln.startswith("[luiviton] ") for ln in lines) and "\r" not in s.getvalue()
    assert len([ln for ln in lines if "frame" in ln]) == 11   # 0 %, 10 %, ... 100 %
    assert lines[-1].endswith("cloth              done in 10.0 s")


def test_json_lines_and_reporter_choice():
    s = io.StringIO()
    _drive(JSONReporter(s))
    assert all(json.loads(ln)["v"] == 1 for ln in s.getvalue().splitlines())
    assert isinstance(reporter("auto", io.StringIO()), LineReporter)   # not a terminal
    assert reporter("none") is None and isinstance(reporter("json"), JSONReporter)


def test_dress_reports_every_cloth_frame(tmp_path):
    """The solver's per-frame callback reaches the API's progress callback (the bar's percentage
    and ETA), from frame 1 to the last, for both the drape and the resize."""
    import sdk
    from sdk.demo import DEMO_CHARACTER, DEMO_GARMENT

    events = []
    opts = sdk.DressOptions(correspondence="nearest", quality="draft", frames=3, static_frames=1,
                            character_frames=1, cache_dir=str(tmp_path), quiet=True)
    res = sdk.dress(DEMO_GARMENT, DEMO_CHARACTER, opts, progress=events.append)
    frames = [e for e in events if e["event"] == "frames" and e["stage"] == "cloth"]
    assert frames and [e["frame"] for e in frames] == list(range(1, frames[-1]["n_frames"] + 1))
    assert frames[-1]["fraction"] == 1.0
    for e in frames:
        validate(e, "progress_event.schema.json", "event")
    events.clear()
    sdk.resize(res, 1.03, progress=events.append)
    assert any(e["event"] == "frames" and e["stage"] == "cloth_resize" for e in events)
