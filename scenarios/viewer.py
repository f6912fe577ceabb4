"""The rerun viewer on a run's recording: a native window where there is a display, or rerun's
web viewer served on this machine (``--web``), which works headless.

Both listen on 127.0.0.1 unless asked otherwise: rerun's own default is every interface. The
viewer runs in its own process group (``python -m rerun`` starts the rerun binary as a child),
so stopping it stops everything it started.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import quote

from fleetslam.scenarios.signals import exit_code_of
from fleetslam.slam.errors import FleetslamError


def recording_in(run_dir: Path) -> Path:
    """The recording of a run folder (or the .rrd file given); FleetslamError if absent. When
    the folder's metrics.json says the recording is incomplete (a killed run, a full disk), a
    warning on stderr says so: the viewer shows what was written."""
    rrd = run_dir / "recording.rrd" if run_dir.is_dir() else run_dir
    if not rrd.is_file():
        raise FleetslamError(
            f"no recording at {rrd}: give a run folder written without --no-record"
        )
    status = _recording_status(rrd.parent / "metrics.json")
    if status is not None and status.get("complete") is False:
        why = status.get("error") or "its run was killed, or is still running"
        print(f"warning: {rrd} is incomplete ({why}): showing what was written", file=sys.stderr)
    return rrd


def _recording_status(metrics: Path) -> dict | None:
    """``recording`` of a run's metrics.json, or None when it cannot be read."""
    try:
        status = json.loads(metrics.read_text()).get("recording")
    except (OSError, ValueError, AttributeError):
        return None
    return status if isinstance(status, dict) else None


def view_recording(run_dir: Path, bind: str = "127.0.0.1", port: int | None = None) -> int:
    """Open the native viewer on a run's recording until it is closed; returns the exit code.
    Without a display, a FleetslamError says how to look at the run instead."""
    rrd = recording_in(run_dir)
    if not has_display():
        raise FleetslamError(
            f"no display (DISPLAY and WAYLAND_DISPLAY are unset): run 'fleetslam view {run_dir} "
            f"--web' and open the printed address, or copy {rrd} to a machine with a display "
            f"and run 'rerun {rrd.name}' there"
        )
    proc = _start(rerun_command(rrd, bind=bind, port=port))
    try:
        code = proc.wait()
    except KeyboardInterrupt as e:
        return exit_code_of(e)
    finally:
        _stop(proc)
    if code != 0:
        raise FleetslamError(
            f"the rerun viewer exited with code {code}; without a working display use "
            f"'fleetslam view {run_dir} --web'",
            1,
        )
    return 0


def serve_web_viewer(run_dir: Path, bind: str, port: int, timeout: float = 60.0) -> int:
    """Serve the recording of ``run_dir`` (a run folder or a .rrd file) with rerun's web
    viewer on ``bind``:``port`` (0: a free port) until interrupted; prints the address to open
    on stdout. Returns the exit code."""
    rrd = recording_in(run_dir)
    port = port or _free_port(bind)
    if not _port_free(bind, port):
        raise FleetslamError(
            f"port {port} on {bind} is in use: give another with --port (0: any free port)"
        )
    grpc_port = _free_port(bind)
    env = {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")}
    cmd = rerun_command(rrd, web=True, bind=bind, port=port, grpc_port=grpc_port)
    proc = _start(cmd, env=env)
    try:
        start = time.monotonic()
        while not _listening(bind, port):
            if proc.poll() is not None:
                raise FleetslamError(
                    f"rerun's web viewer exited with code {proc.returncode} before serving"
                )
            if time.monotonic() - start > timeout:
                raise FleetslamError(
                    f"rerun's web viewer did not start serving on {bind}:{port} in {timeout} s"
                )
            time.sleep(0.1)
        print(f"serving {rrd} on {bind}, port {port}; open this address (Ctrl-C to stop):",
              file=sys.stderr)  # fmt: skip
        print(web_viewer_url(bind, port, grpc_port), flush=True)
        code = proc.wait()
        return 0 if code in (0, -2, 130) else 1
    except KeyboardInterrupt as e:
        _stop(proc)
        print("stopped the web viewer", file=sys.stderr)
        return exit_code_of(e)
    finally:
        _stop(proc)


def has_display(environ=None, platform: str | None = None) -> bool:
    """Whether a native window can open: on Linux (and other X11/Wayland systems) DISPLAY or
    WAYLAND_DISPLAY must be set; macOS and Windows always have a display."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform.startswith(("darwin", "win", "cygwin")):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def rerun_command(
    rrd: Path,
    *,
    web: bool = False,
    bind: str = "127.0.0.1",
    port: int | None = None,
    grpc_port: int | None = None,
) -> list[str]:
    """The command line of rerun 0.41's viewer on ``rrd``. Native: the viewer's own gRPC server
    listens on ``bind`` (``port``, rerun's default 9876). ``web``: rerun serves its web viewer
    over HTTP on ``bind``:``port`` and the recording over gRPC on ``bind``:``grpc_port``, and
    opens no browser (``--serve-web``, not ``--web-viewer``), so it works headless."""
    cmd = [sys.executable, "-m", "rerun", "--bind", bind]
    if web:
        cmd += ["--serve-web", "--web-viewer-port", str(port if port is not None else 9090)]
        if grpc_port is not None:
            cmd += ["--port", str(grpc_port)]
    elif port is not None:
        cmd += ["--port", str(port)]
    return [*cmd, str(rrd)]


def web_viewer_url(host: str, port: int, grpc_port: int) -> str:
    """The address to open in a browser for a web viewer served by ``rerun_command(web=True)``."""
    if host in ("0.0.0.0", "::", ""):
        host = "127.0.0.1"
    url_host = f"[{host}]" if ":" in host else host
    proxy = f"rerun+http://{url_host}:{grpc_port}/proxy"
    return f"http://{url_host}:{port}/?url={quote(proxy, safe='')}"


def _free_port(bind: str) -> int:
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind((bind, 0))
        return s.getsockname()[1]


def _port_free(bind: str, port: int) -> bool:
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind((bind, port))
        except OSError:
            return False
    return True


def _listening(host: str, port: int) -> bool:
    if host in ("0.0.0.0", "::"):
        host = "127.0.0.1" if host == "0.0.0.0" else "::1"
    try:
        with socket.create_connection((host, port), timeout=0.2):
            return True
    except OSError:
        return False


def _start(cmd: list[str], **kwargs) -> subprocess.Popen:
    """Start a viewer in its own process group: ``python -m rerun`` runs the rerun binary as
    a child, and stopping only the wrapper would leave the binary serving."""
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, start_new_session=True, **kwargs)


def _stop(proc: subprocess.Popen, wait: float = 5.0) -> None:
    """Stop a viewer started by ``_start`` and everything it started: SIGTERM to its process
    group, SIGKILL if it is still there after ``wait`` seconds."""
    if os.name != "posix":  # pragma: no cover
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                proc.kill()
        return
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            return
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            proc.poll()  # reap the wrapper
            try:
                os.killpg(proc.pid, 0)
            except (ProcessLookupError, PermissionError):
                return  # the whole group is gone
            time.sleep(0.05)
