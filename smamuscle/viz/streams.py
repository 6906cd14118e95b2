"""Rerun streams, viewers and the recorded entry points used by the CLI.

:class:`Stream` opens a recording with its sinks (an ``.rrd`` file, a spawned native
viewer, a web viewer served on 127.0.0.1); :func:`record_run` and
:func:`record_montecarlo` simulate while a :class:`~smamuscle.viz.recorder.Recorder`
observes; :func:`viewing_advice` says how to open a file, with or without a display.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path
from urllib.parse import quote

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from ..files import current_umask, remove_stale_temporaries, temporary_prefix
from ..simulate import simulate
from .recorder import APP_ID, PANELS, Recorder, send_properties

SERVE_PORTS = (9876, 9090)  # gRPC, web viewer; both bound to 127.0.0.1


class Stream:
    """A recording stream with its sinks: file, spawned viewer and/or local web viewer."""

    def __init__(self, recording_id: str, path=None, spawn: bool = False, serve: bool = False,
                 serve_ports: tuple[int, int] = SERVE_PORTS):
        if not (path or spawn or serve):
            raise ValueError("give a path, spawn=True or serve=True: a recording needs somewhere to go")
        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id, send_properties=False)
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self.server: subprocess.Popen | None = None
        self.web_url: str | None = None
        sinks: list[rr.FileSink | rr.GrpcSink] = []
        self.path: Path | None = Path(path) if path else None
        self.partial: Path | None = _partial_name(self.path) if self.path else None
        if self.partial is not None:
            sinks.append(rr.FileSink(str(self.partial)))   # renamed onto path once flushed (close)
        if spawn:
            rr.spawn(port=9877, connect=False, executable_path=rerun_executable(), recording=self.rec)
            sinks.append(rr.GrpcSink("rerun+http://127.0.0.1:9877/proxy"))
        if serve:
            taken = busy_port(serve_ports)
            if taken:
                raise ValueError(f"port {taken[0]} ({taken[1]}) on 127.0.0.1 is in use; stop what holds it")
            grpc, web = serve_ports
            self.server = subprocess.Popen(
                [rerun_executable(), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc),
                 "--web-viewer-port", str(web)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            _wait_for_port(grpc, self.server)
            url = f"rerun+http://127.0.0.1:{grpc}/proxy"
            self.web_url = f"http://127.0.0.1:{web}/?url={quote(url, safe='')}"
            sinks.append(rr.GrpcSink(url))
        self.rec.set_sinks(*sinks)

    def _finish_file(self, closed: bool = True) -> None:
        """Check the flushed partial file and rename it onto the path (an existing file is
        replaced only now); ``closed``: the sink has written its footer too."""
        if self.path is not None and self.partial is not None and self.partial.exists():
            check_complete(self.partial, self.path, closed)
            os.chmod(self.partial, 0o666 & ~current_umask())
            os.replace(self.partial, self.path)

    def close(self, wait: bool = True, message: str = "") -> None:
        """Flush everything and move the file into place (before serving, so a web viewer's
        user has the file); with a web viewer, keep serving until Ctrl-C if ``wait``."""
        try:
            self.rec.flush()
            if self.server is not None:
                self._finish_file(closed=False)       # its footer follows at disconnect
                print(f"smamuscle: {message + '; ' if message else ''}Rerun web viewer at "
                      f"{self.web_url}", file=sys.stderr)
                if wait:
                    print("smamuscle: press Ctrl-C to stop serving", file=sys.stderr)
                    self.server.wait()
        except KeyboardInterrupt:
            pass
        finally:
            self.rec.disconnect()
            try:
                self._finish_file()
            finally:
                if self.server is not None and self.server.poll() is None:
                    self.server.terminate()
                    self.server.wait(timeout=10)


#: below this much free space, an incomplete recording is put down to a full disk
FULL_DISK_BYTES = 1 << 20


def check_complete(partial: Path, path: Path, closed: bool = True) -> None:
    """Read the recording ``partial`` back; if a write failed (a full disk), it is truncated:
    delete it and raise OSError (ENOSPC if the disk is full), keeping any old ``path``.

    Rerun's file sink writes in a background thread and reports no error, so the file
    itself is the only witness. A closed file must also end with its footer."""
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            for _ in RrdReader(str(partial)).stream():         # chunk by chunk: nothing is kept
                pass
        damage = "it has no footer" if closed and any("footer" in str(w.message) for w in caught) else None
    except RuntimeError as problem:
        damage = str(problem).split(": ", 1)[-1]
    if damage is None:
        return
    partial.unlink(missing_ok=True)
    full = shutil.disk_usage(partial.parent).free < FULL_DISK_BYTES
    cause = "no space left on the device" if full else "a write failed (a full disk or a file size limit?)"
    kept = "the old file is kept" if path.exists() else "no file was written"
    raise OSError(errno.ENOSPC if full else errno.EIO,
                  f"the recording could not be written completely: {cause} ({damage}); {kept}", str(path))


def _partial_name(path: Path) -> Path:
    """Where a recording is written until it is flushed: hidden, beside ``path``; the
    partial files of writers that died (SIGKILL) are removed first."""
    remove_stale_temporaries(path)
    return path.with_name(f"{temporary_prefix(path)}partial")


def rerun_executable() -> str:
    """The Rerun CLI binary shipped with rerun-sdk (not the Python wrapper script)."""
    import rerun_cli
    binary = Path(rerun_cli.__file__).parent / "rerun"
    return str(binary if binary.exists() else Path(sys.executable).parent / "rerun")


def rerun_command() -> str:
    """How to call the ``rerun`` command from here: ``rerun`` if it is on PATH, else the
    script installed beside this Python (e.g. ``.venv/bin/rerun``)."""
    beside = Path(sys.executable).parent / "rerun"
    on_path = shutil.which("rerun")
    if on_path and Path(on_path).resolve() == beside.resolve():
        return "rerun"
    try:
        return str(beside.relative_to(Path.cwd()))
    except ValueError:
        return str(beside)


def has_display() -> bool:
    """True where a native viewer window can open (macOS, Windows, or an X11/Wayland
    server that answers)."""
    return display_problem() is None


def display_problem(timeout_s: float = 1.0) -> str | None:
    """Why no native viewer window can open here, or None if one can: on Linux, a Wayland
    or X11 server must accept a connection on the socket that WAYLAND_DISPLAY or DISPLAY
    names (a stale DISPLAY would make the viewer hang)."""
    if sys.platform != "linux":
        return None
    wayland, x11 = os.environ.get("WAYLAND_DISPLAY"), os.environ.get("DISPLAY")
    if not (wayland or x11):
        return "neither DISPLAY nor WAYLAND_DISPLAY is set"
    tried = []
    if wayland:
        path = wayland if os.path.isabs(wayland) else os.path.join(os.environ.get("XDG_RUNTIME_DIR", ""), wayland)
        if _answers(socket.AF_UNIX, path, timeout_s):
            return None
        tried.append(f"WAYLAND_DISPLAY={wayland} does not answer (no server at {path})")
    if x11:
        host, _, rest = x11.rpartition(":")
        number = rest.split(".")[0]
        if host in ("", "unix") and number.isdigit():
            path = f"/tmp/.X11-unix/X{number}"
            if _answers(socket.AF_UNIX, path, timeout_s) or _answers(socket.AF_UNIX, "\0" + path, timeout_s):
                return None                                   # a socket file, or Linux's abstract one
            tried.append(f"DISPLAY={x11} does not answer (no X server at {path})")
        elif number.isdigit():
            if _answers(socket.AF_INET, (host, 6000 + int(number)), timeout_s):
                return None
            tried.append(f"DISPLAY={x11} does not answer (no X server at {host}:{6000 + int(number)})")
        else:
            tried.append(f"DISPLAY={x11} is not a display name like :0 or host:0")
    return "; ".join(tried)


def _answers(family, address, timeout_s: float) -> bool:
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.settimeout(timeout_s)
        try:
            s.connect(address)
        except (OSError, ValueError):
            return False
    return True


def viewing_advice(path) -> list[str]:
    """Lines saying how to open the recording ``path``, the web viewer first without a display."""
    rerun = rerun_command()
    native = f"{rerun} {path}" + ("" if has_display() else "   (native viewer: needs a display)")
    web = f"{rerun} --web-viewer --bind 127.0.0.1 {path}   (web viewer: open the URL it prints)"
    check = f"{rerun} rrd verify {path}   (check the file)"
    return [native, web, check] if has_display() else [web, native, check]


def busy_port(ports=SERVE_PORTS):
    """The first of ``ports`` (gRPC, web viewer) that something on 127.0.0.1 already
    holds, with its role, or None."""
    for port, role in zip(ports, ("gRPC", "web viewer")):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return port, role
    return None


def _wait_for_port(port: int, process, timeout_s: float = 15.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"rerun server exited with code {process.returncode}; is port {port} free?")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    process.terminate()
    raise RuntimeError(f"rerun server did not listen on 127.0.0.1:{port} within {timeout_s} s")


def record_run(scenario, seed: int = 0, run_index: int = 0, path=None, spawn: bool = False,
               serve: bool = False, n_steps: int | None = None, *, wait: bool = True,
               serve_ports: tuple[int, int] = SERVE_PORTS, setup=None):
    """Simulate run ``run_index`` of ``scenario`` while recording it; returns the Trace.

    If the simulation raises, everything simulated so far is still sent and flushed
    (the file stays loadable), the error is logged as an ERROR TextLog, and the error
    is re-raised. With ``serve`` the web viewer keeps serving until Ctrl-C (``wait``).
    """
    stream = Stream(f"{scenario.name}/seed-{seed}/run-{run_index}", path, spawn, serve, serve_ports)
    recorder, summary = Recorder(stream.rec, scenario, seed, 0, run_index=run_index), "simulation failed"
    try:
        trace = simulate(scenario, seed, runs=[run_index], observers=(recorder,), n_steps=n_steps, setup=setup)
        summary = recorder.finish(trace)
        return trace
    except BaseException as error:
        recorder.fail(error)
        raise
    finally:
        stream.close(wait=wait, message=summary)


def record_montecarlo(results, scenario, seed: int, path, example_runs: int = 3,
                      n_steps: int | None = None, setup=None) -> list:
    """Settling histograms of Monte Carlo results plus ``example_runs`` recorded runs.

    ``results`` is one :class:`~smamuscle.montecarlo.MonteCarloResult` or a dict
    name -> result. Example run k is ``simulate(scenario, seed, [k])`` under
    ``examples/run_k/``. Returns the example Traces.
    """
    if not isinstance(results, dict):
        results = {results.scenario: results}
    stream = Stream(f"{scenario.name}/seed-{seed}/montecarlo", path)
    send_properties(stream.rec, scenario, seed, range(example_runs), montecarlo=json.dumps(
        {name: {"runs": r.runs, "horizon_steps": r.horizon_steps, "settling_step": r.settling_statistics}
         for name, r in results.items()}))
    for name, result in results.items():
        if result.histogram:
            stream.rec.log(f"montecarlo/{name}/settling_histogram",
                           rr.BarChart(np.asarray(result.histogram, dtype=float)), static=True)
        stats = "\n".join(f"- {k}: {'n/a' if v is None else v}" for k, v in result.settling_statistics.items())
        stream.rec.log(f"montecarlo/{name}/statistics", rr.TextDocument(
            f"## {name}\n{result.runs} runs, seed {result.seed}, horizon {result.horizon_steps} steps\n\n"
            f"settling step:\n{stats}", media_type=rr.MediaType.MARKDOWN), static=True)
    traces, recorders = [], []
    try:
        for k in range(example_runs):
            recorders.append(Recorder(stream.rec, scenario, seed, 0, run_index=k, prefix=f"examples/run_{k}",
                                      properties=False, blueprint=False))
            traces.append(simulate(scenario, seed, runs=[k], observers=(recorders[-1],), n_steps=n_steps,
                                   setup=setup))
            recorders[-1].finish(traces[-1])
    except BaseException as error:
        if recorders:
            recorders[-1].fail(error)
        raise
    finally:
        views: list[rrb.Container] = [
            rrb.Vertical(rrb.BarChartView(origin=f"montecarlo/{name}/settling_histogram", name=name),
                         rrb.TextDocumentView(origin=f"montecarlo/{name}/statistics"), row_shares=[3, 1])
            for name in results]
        started = [r.layout() for r in recorders if r.started]
        if started:
            views.append(rrb.Tabs(*started, name="example runs"))
        stream.rec.send_blueprint(rrb.Blueprint(rrb.Horizontal(*views), *PANELS),
                                  make_active=False, make_default=True)
        stream.close()
    return traces
