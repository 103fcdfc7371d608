"""The CLI's recording flags as plain values, and a run's recording from
opening to serving it after the run (``subcdm simulate`` and ``subcdm run``).

The recorder itself: rerun_draw.py (what a recording holds) and
rerun_sinks.py (a file, a viewer, the web viewer)."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Optional

from subcdm.orchestrator.observing.rerun_sinks import WEB_BIND, RerunStream


@dataclass(frozen=True)
class RecordingOptions:
    """What to record and where to show it (the CLI's recording flags, as values)."""
    rrd: Optional[str] = None          # the .rrd file, or None
    spawn: bool = False                # start the native viewer and stream to it
    connect_url: Optional[str] = None  # stream to a running viewer
    serve_web: bool = False            # gRPC + Rerun's web viewer, kept up after the run
    web_bind: str = WEB_BIND
    links: bool = False                # a line between every two robots within radio range

    @property
    def anything(self) -> bool:
        return bool(self.rrd or self.spawn or self.connect_url or self.serve_web)


def open_recording(opts: RecordingOptions, cfg, engine: str):
    """The run's RerunStream as ``opts`` ask, or None if nothing is to be recorded."""
    if not opts.anything:
        return None
    r = RerunStream(cfg, engine, rrd_path=opts.rrd, spawn=opts.spawn, connect_url=opts.connect_url,
                  serve_web=opts.serve_web, links=opts.links, web_bind=opts.web_bind)
    if r.web_url:
        print(f"Rerun web viewer: {r.web_url}", file=sys.stderr)
    return r


def observers_of(recording) -> list:
    return [recording.observer] if recording is not None else []


def end_recording(recording, result: dict) -> Optional[str]:
    """Close the recording and name its file in the result; the one-line
    problem if the recording is not whole (a full disk), else None."""
    if recording is None:
        return None
    error = recording.close()
    if recording.rrd_path:
        result["recording"] = recording.rrd_path
    return error


def serve_recording(recording) -> None:
    """With ``--serve-web``: keep serving the finished run until Ctrl-C."""
    if recording is None or not recording.serve_web:
        return
    print(f"serving the recording at {recording.web_url} (Ctrl-C to stop)", file=sys.stderr)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    recording.stop_serving()
