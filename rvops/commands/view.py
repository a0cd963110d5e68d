"""``rvops view``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rvops.atomic import check_outputs
from rvops.replay.viewer import check_recording, open_in_viewer, screenshot, serve_web


def main(
    recording: Annotated[Path, typer.Argument(help="An .rrd written by rvops analyze.")],
    screenshot_png: Annotated[
        Path | None,
        typer.Option(
            "--screenshot",
            help="Render the default layout to this PNG without a display, then exit.",
        ),
    ] = None,
    at: Annotated[
        float | None,
        typer.Option(
            "--at",
            help="With --screenshot: mission elapsed time (s) to show (default: last epoch).",
        ),
    ] = None,
    web: Annotated[
        bool,
        typer.Option(
            "--web",
            help="Serve Rerun's web viewer on 127.0.0.1 and print the URL to open in a "
            "browser (Ctrl-C stops it). Works without a display.",
        ),
    ] = False,
    web_port: Annotated[
        int | None,
        typer.Option("--web-port", help="With --web: HTTP port (default: a free one).", min=1),
    ] = None,
):
    """Open a recording in a new Rerun viewer window, serve it to a browser (--web), or
    render it headless to a PNG (--screenshot). Without a display, the window cannot open:
    the command says so and exits 1."""
    check_recording(recording)
    if screenshot_png is not None:
        check_outputs([screenshot_png], [recording])
        method = screenshot(recording, screenshot_png, at)
        typer.echo(f"wrote {screenshot_png} ({method})")
    elif web:
        _serve(recording, web_port)
    else:
        open_in_viewer(recording)
        typer.echo(f"opened {recording} in a new Rerun viewer window")


def _serve(recording: Path, web_port: int | None) -> None:
    server = serve_web(recording, web_port)
    try:  # from before the URL is printed: a Ctrl-C right after it still stops cleanly
        typer.echo(f"serving {recording} in Rerun's web viewer: open {server.url} (Ctrl-C stops)")
        server.process.wait()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    typer.echo("web viewer stopped")
