"""The demo's model server: import torch and load the models once, then fork one kernel per page.

Every page of the classroom demo runs in its own Jupyter kernel. Started the usual way, each kernel
imports torch, ipywidgets and pythreejs and loads the checkpoints itself: seconds of CPU and a few
hundred MB per student. In fork mode (``pandas-nb demo --kernels fork``, the default on Linux) the
demo first starts this server, which does that work once, then waits on a Unix socket. The kernel
command Jupyter runs (``_kernel_client.py``) asks it for a kernel; the server forks, and the child
becomes an ordinary IPython kernel (``ipykernel``) that finds the modules imported and the models
loaded (:func:`pandas_nb.demo.app.preload`). After a fork the pages that nobody writes to (the code
of the libraries, the model weights, the Poisson factors) stay shared between all kernels, so each
kernel adds only what it changes: its widgets, its frames and the Python objects it touches.

The server runs torch on one thread (forking after torch has started worker threads is unsafe),
which is what the demo uses anyway. It exits when the process that started it ends (Linux's
parent-death signal), and stops its kernels then.

    python -m pandas_nb.demo.forkserver --socket PATH [--models hand,body]

prints ``ready`` on its standard output once the models are loaded.
"""
from __future__ import annotations

import argparse
import json
import os
import selectors
import signal
import socket
import sys
import time
import traceback

__all__ = ["preload_kernel_modules", "serve", "main"]


def _set_parent_death_signal(signum=signal.SIGTERM):
    """Ask Linux to send ``signum`` to this process when its parent ends (no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(1, int(signum), 0, 0, 0)       # PR_SET_PDEATHSIG


def preload_kernel_modules(models=None, gallery_dir=None):
    """Import what a demo kernel imports and load the models; returns the seconds it took.

    Runs in the model server before any fork: torch (on one thread), the kernel (ipykernel,
    IPython), the widgets (ipywidgets, pythreejs) and :func:`pandas_nb.demo.app.preload`, which
    loads each model with the codes of all its gallery targets and decodes one frame, so that a
    forked kernel writes as little as possible to the memory it shares.
    """
    t0 = time.perf_counter()
    import torch

    torch.set_num_threads(1)
    import gc

    import ipykernel.kernelapp  # noqa: F401
    import ipywidgets  # noqa: F401
    import pythreejs  # noqa: F401

    from . import app

    app.preload(models, gallery_dir)
    gc.collect()
    gc.freeze()        # the objects loaded so far stay out of the collector's passes: fewer pages copied
    return time.perf_counter() - t0


def _run_kernel(request, fds):
    """In the forked child: become the IPython kernel of ``request`` (never returns)."""
    status = 1
    try:
        os.setsid()                                 # Ctrl-C in the teacher's terminal reaches the server only
        _set_parent_death_signal(signal.SIGKILL)    # the model server gone: this kernel goes too
        for target, fd in zip((0, 1, 2), fds):
            os.dup2(fd, target)
            os.close(fd)
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGCHLD, signal.SIGHUP):
            signal.signal(s, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        os.environ.clear()
        os.environ.update(request["env"])
        os.chdir(request["cwd"])
        # the kernel watches the model server as its parent (and prints no terminal banner); ipywidgets
        # registers its comm targets when imported into a running kernel, and here it came first
        argv = [*request["argv"], f"--IPKernelApp.parent_handle={os.getppid()}",
                "--IPKernelApp.exec_lines=['import ipywidgets', 'ipywidgets.register_comm_target()']"]
        sys.argv = ["ipykernel_launcher", *argv]
        from ipykernel.kernelapp import IPKernelApp

        IPKernelApp.launch_instance(argv=argv)
        status = 0
    except SystemExit as err:
        status = err.code if isinstance(err.code, int) else (0 if err.code is None else 1)
    except BaseException:
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(status)


def serve(path, ready=None):
    """Accept kernel requests on the Unix socket ``path`` until SIGTERM (see the module docstring).

    ``ready``: a callable run once the socket listens (the command line prints ``ready``).
    """
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    if os.path.exists(path):
        os.unlink(path)
    old = os.umask(0o077)                 # only this user may ask for kernels
    try:
        listener.bind(path)
    finally:
        os.umask(old)
    listener.listen(64)
    sel = selectors.DefaultSelector()
    sel.register(listener, selectors.EVENT_READ)
    children = {}                         # pid -> client connection
    stopping = []

    def stop(_signum, _frame):
        stopping.append(True)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # Ctrl-C stops the demo server, which stops us
    if ready is not None:
        ready()
    try:
        while not stopping:
            for key, _ in sel.select(timeout=0.2):
                if key.fileobj is listener:
                    conn, _ = listener.accept()
                    try:
                        data, fds, _, _ = socket.recv_fds(conn, 1 << 20, 3)
                        request = json.loads(data)
                    except (OSError, ValueError) as err:
                        conn.close()
                        print(f"pandas-nb model server: a bad kernel request ({err})", file=sys.stderr, flush=True)
                        continue
                    pid = os.fork()
                    if pid == 0:
                        listener.close()
                        for other in children.values():
                            other.close()
                        conn.close()
                        _run_kernel(request, fds)
                    for fd in fds:
                        os.close(fd)
                    children[pid] = conn
                    conn.send(json.dumps({"pid": pid}).encode())
                    sel.register(conn, selectors.EVENT_READ, pid)
                else:                                 # a client closed: it was killed, kill its kernel
                    pid = key.data
                    try:
                        gone = not key.fileobj.recv(16)
                    except OSError:
                        gone = True
                    if gone:
                        sel.unregister(key.fileobj)
                        try:
                            os.kill(pid, signal.SIGKILL)
                        except ProcessLookupError:
                            pass
            while children:                          # reap the kernels that ended, tell their clients
                try:
                    pid, status = os.waitpid(-1, os.WNOHANG)
                except ChildProcessError:
                    break
                if pid == 0:
                    break
                conn = children.pop(pid, None)
                if conn is not None:
                    try:
                        sel.unregister(conn)
                    except (KeyError, ValueError):
                        pass
                    try:
                        conn.send(json.dumps({"exit": os.waitstatus_to_exitcode(status)}).encode())
                    except OSError:
                        pass
                    conn.close()
    finally:
        for pid in list(children):
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        listener.close()
        if os.path.exists(path):
            os.unlink(path)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m pandas_nb.demo.forkserver", description=__doc__.splitlines()[0])
    p.add_argument("--socket", required=True, help="Unix socket path to listen on")
    p.add_argument("--models", default="", help="comma-separated model names (default: every demo model)")
    a = p.parse_args(argv)
    _set_parent_death_signal(signal.SIGTERM)
    models = [m for m in a.models.split(",") if m] or None
    seconds = preload_kernel_modules(models)
    print(f"pandas-nb model server: models loaded in {seconds:.1f} s", file=sys.stderr, flush=True)
    serve(a.socket, ready=lambda: print("ready", flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
