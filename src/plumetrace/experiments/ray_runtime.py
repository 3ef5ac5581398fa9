"""Ray for a sweep: start a local Ray (or join a cluster after probing its address), stop it
leaving no process or folder behind, keep the process's signal handlers, and turn Ray's errors
into one line.

A local Ray's processes are this process's descendants started after it, or name its temporary
folder on their command line; ``end_local_ray`` ends any that ``ray.shutdown`` leaves (an
interrupted ``ray.init`` does). ``check_reachable`` speaks just enough HTTP/2 to tell a Ray
cluster's gRPC port from anything else within ``PROBE_S`` seconds, before ``ray.init`` would wait.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from plumetrace.errors import PlumetraceError


def start_ray(address: str | None, saved: dict) -> str | None:
    """Join the cluster at ``address``, or start a local Ray on this machine's cores; returns the
    local Ray's temporary folder (None on a cluster). A failure is a one-line error."""
    import ray

    if address:
        check_reachable(address)
    temp = None
    try:
        if address:
            with _time_limit(JOIN_S, f"no Ray cluster joined within {JOIN_S:g} s"):
                ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
        else:
            _EARLIER_CHILDREN.clear()
            _EARLIER_CHILDREN.update(_descendants(_processes()))
            temp = tempfile.mkdtemp(prefix="plumetrace-ray-")
            ray.init(
                num_cpus=os.cpu_count() or 1,
                include_dashboard=False,
                log_to_driver=False,
                logging_level=logging.WARNING,
                _temp_dir=temp,
            )
    except BaseException as exc:  # an interrupt too: no Ray process or temporary folder is left behind
        ray.shutdown()
        if temp is not None:
            end_local_ray(temp)
        if isinstance(exc, (ConnectionError, RuntimeError, ValueError, OSError, EOFError)):
            where = f"the Ray cluster at {address!r}" if address else "a local Ray"
            note = disk_note(None, temp or tempfile.gettempdir())
            raise PlumetraceError(f"could not start or join {where}: {error_line(exc)}{note}") from None
        if isinstance(exc, SystemExit):  # ray.init's own SIGTERM handler: stop as the CLI's would
            raise KeyboardInterrupt from None
        raise
    finally:
        restore_signals(saved, only=("SIGTERM",))
    return temp


JOIN_S = 20.0
"""How long ray.init may take to join --address (it waits minutes for a gRPC server that is not Ray)."""


@contextmanager
def _time_limit(seconds: float, message: str):
    """TimeoutError(message) if the block runs longer than ``seconds`` (SIGALRM; main thread only)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def expired(signum, frame):
        raise TimeoutError(message)

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def sigterm_stops_at_once() -> None:
    """During the sweep, SIGTERM stops it at once (KeyboardInterrupt), where Ctrl-C goes to Tune,
    which first saves its experiment state (10 s here; nothing here reads it): a scheduler's stop
    must be quick. Each trial has written its own record when it finished. Restored after the sweep."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop_now)


def _stop_now(signum, frame):
    raise KeyboardInterrupt


_EARLIER_CHILDREN: set[int] = set()
"""This process's descendants from before the local Ray started (not Ray's: never ended by it)."""


def _processes() -> dict[int, tuple[int, bytes]]:
    """Every process's parent and command line, by process id."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            found[int(stat.parent.name)] = (parent, (stat.parent / "cmdline").read_bytes())
        except (OSError, ValueError, IndexError):
            continue  # gone meanwhile
    return found


def _descendants(processes: dict) -> set[int]:
    ours, frontier = set(), {os.getpid()}
    while frontier:
        frontier = {pid for pid, (parent, _) in processes.items() if parent in frontier} - ours
        ours |= frontier
    return ours


def end_local_ray(temp: str) -> None:
    """Remove the local Ray's folder, after ending any of its processes still running: an
    interrupted ray.init leaves the ones it had started, unknown to ray.shutdown. They are the
    descendants this process got since the local Ray started, or name the folder on their command
    line (those whose parent has gone)."""
    import signal

    processes = _processes()
    named = {pid for pid, (_, cmdline) in processes.items() if temp.encode() in cmdline}
    for pid in ((_descendants(processes) - _EARLIER_CHILDREN) | named) - {os.getpid()}:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass  # gone already, or not ours to end
    shutil.rmtree(temp, ignore_errors=True)


def full_text(error) -> str:
    import traceback

    text = str(error).strip()
    if isinstance(error, BaseException) and error.__traceback__ is not None and "Traceback" not in text:
        text = "".join(traceback.format_exception(error)).strip()
    return text or type(error).__name__


def error_line(error) -> str:
    """One line for an error: the original exception of a Ray task error, the last line of a
    traceback, else the message's first line (Ray's out-of-memory paragraph starts with its gist)."""
    cause = getattr(error, "cause", None)
    if isinstance(cause, BaseException) and cause is not error:
        error = cause
    lines = [ln.strip() for ln in str(error).splitlines() if ln.strip()]
    if not lines:
        return type(error).__name__
    if any(ln.startswith("Traceback (most recent call last)") for ln in lines):
        return lines[-1]
    line = lines[0]
    return line if isinstance(error, PlumetraceError) else f"{type(error).__name__}: {line}"


def disk_note(*paths) -> str:
    """ "; No space left on device ..." when a disk the sweep writes to is full (Ray then fails in
    ways that do not say so), else ""."""
    for path in paths:
        if path is None:
            continue
        existing = next((p for p in (Path(path), *Path(path).parents) if p.exists()), None)
        try:
            free = shutil.disk_usage(existing).free if existing is not None else None
        except OSError:
            continue
        if free is not None and free < 16 * 2**20:
            return f"; No space left on device: {str(existing)!r} has {free // 1024} KiB free"
    return ""


SIGNALS = ("SIGINT", "SIGTERM", "SIGUSR1")


def signal_handlers() -> dict:
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    return {name: signal.getsignal(getattr(signal, name)) for name in SIGNALS}


def restore_signals(saved: dict, only=SIGNALS) -> None:
    """Put back the handlers from before Ray: ray.init's SIGTERM handler exits at once (the CLI's
    handles SIGTERM as Ctrl-C, so Tune stops the trials and the finished ones are written), and
    Tune leaves its SIGINT/SIGUSR1 handlers installed after fit."""
    import signal

    for name in only:
        if saved.get(name) is not None:
            signal.signal(getattr(signal, name), saved[name])


PROBE_S = 5.0
"""How long --address gets to accept a connection and to answer as a Ray cluster does."""
HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
"""A gRPC client's first bytes (the HTTP/2 preface and an empty SETTINGS frame)."""


def check_reachable(address: str) -> None:
    """A HOST:PORT (or ray://HOST:PORT) address is a one-line error at once unless something there
    answers as a Ray cluster does: Ray's GCS and its client server speak gRPC, so they answer an
    HTTP/2 preface with a SETTINGS frame. Ray itself waits minutes for anything else (nothing
    listening, a server that stays silent or answers otherwise). "auto" and other forms are left to Ray."""
    import re
    import socket

    m = re.fullmatch(r"(?:ray://)?\[?([\w.\-:]+?)\]?:(\d+)", address)
    if m is None:
        return
    hint = "start one with `ray start --head` and give its address, or leave --address out for a local Ray"
    try:
        conn = socket.create_connection((m.group(1), int(m.group(2))), timeout=PROBE_S)
    except OSError as exc:
        reason = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise PlumetraceError(f"--address {address!r}: no Ray cluster answers there ({reason}); {hint}") from None
    with conn:
        try:
            conn.settimeout(PROBE_S)
            conn.sendall(HTTP2_PREFACE)
            head = _read_upto(conn, 9)
        except TimeoutError:
            raise PlumetraceError(
                f"--address {address!r} is not a Ray cluster (no answer within {PROBE_S:g} s); {hint}"
            ) from None
        except OSError:  # reset: it hung up
            head = b""
    if len(head) < 9 or head[3] != 0x4:  # the frame type of SETTINGS
        said = "closed the connection" if not head else "answered, but not as Ray's gRPC server does"
        raise PlumetraceError(f"--address {address!r} is not a Ray cluster (it {said}); {hint}")
    if not address.startswith("ray://"):
        _check_gcs(address, f"{m.group(1)}:{m.group(2)}", hint)


def _check_gcs(address: str, target: str, hint: str) -> None:
    """A gRPC server at ``target`` is not Ray's GCS if it does not know the first call ray.init makes
    (its cluster id), which ray.init would retry for minutes."""
    try:
        import grpc
        from ray.core.generated import gcs_service_pb2, gcs_service_pb2_grpc
    except ImportError:  # another Ray layout: ray.init's own time limit (JOIN_S) still applies
        return
    with grpc.insecure_channel(target) as channel:
        try:
            gcs_service_pb2_grpc.NodeInfoGcsServiceStub(channel).GetClusterId(
                gcs_service_pb2.GetClusterIdRequest(), timeout=PROBE_S
            )
        except grpc.RpcError as exc:
            if exc.code() != grpc.StatusCode.UNIMPLEMENTED:  # Ray's (it may ask for a token); else ray.init says
                return
            raise PlumetraceError(
                f"--address {address!r} is not a Ray cluster (its gRPC server answers {exc.code().name} "
                f"to Ray's first call); {hint}"
            ) from None


def _read_upto(conn, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = conn.recv(n - len(data))
        if not chunk:
            break
        data += chunk
    return data
