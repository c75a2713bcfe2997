"""The classroom demo: the widget app of :mod:`pandas_nb.demo.app` as a web page with no code.

``pandas-nb demo`` (or ``python -m pandas_nb demo``, or ``bash scripts/demo.sh`` from a clone)
serves ``demo.ipynb`` beside this file with Voilà, which runs the notebook in a kernel and shows
only its widgets. The notebook is two lines: it calls :func:`app_from_environment`, which reads
the models and the output folder that :func:`run_demo` put into the environment.

The kernel runs torch on one thread unless ``OMP_NUM_THREADS`` says otherwise (on a busy
two-core machine two threads made a slider step ten times slower, not faster).

Safety: the server listens on 127.0.0.1 unless ``--host``/``--network`` says otherwise, and any
other address needs a token (generated when none is given, printed on start). Saved files go
under the ``--out`` folder only (:func:`pandas_nb.demo.app.output_path`). The page loads nothing
from outside the server: the Voilà template ``pandas-nb`` (``jupyter/voila/templates/``) drops the
lab template's two links to a CDN.

A class (:mod:`pandas_nb.demo.classroom`): ``--class-size N`` (default 4) pages are served at once,
from N kernels started with the server and that have already run the notebook; a student beyond N
gets a waiting page at once. With ``--kernels fork`` (the default on Linux) the kernels are forked
from one model server that imported torch and loaded the models once
(:mod:`pandas_nb.demo.forkserver`), so that they share that memory; ``--kernels plain`` starts
each kernel on its own. A kernel left idle with no browser connected (a tab closed without
notice) is reclaimed after ``--reclaim-after`` seconds.
"""
from __future__ import annotations

import argparse
import os
import secrets
from pathlib import Path

__all__ = ["NOTEBOOK", "ENV_MODELS", "ENV_OUT", "LOOPBACK", "add_arguments", "app_from_environment",
           "server_settings", "voila_argv", "classroom_argv", "default_kernel_mode", "run_demo"]

HERE = Path(__file__).resolve().parent
#: the notebook Voilà serves
NOTEBOOK = HERE / "demo.ipynb"
#: Jupyter data folder that holds the ``pandas-nb`` Voilà template
TEMPLATE_ROOT = HERE / "jupyter"
#: environment variables that carry the settings into the kernel
ENV_MODELS = "PANDAS_NB_DEMO_MODELS"
ENV_OUT = "PANDAS_NB_DEMO_OUT"
#: the model server's socket in fork mode (classroom.ENV_SOCKET)
ENV_SOCKET = "PANDAS_NB_DEMO_ZYGOTE"
#: addresses that only this machine can reach
LOOPBACK = ("127.0.0.1", "localhost", "::1")
DEFAULT_PORT = 8866
#: pages served at once by default (classroom.DEFAULT_CLASS_SIZE; kept here so that --help imports no Voila)
DEFAULT_CLASS_SIZE = 4
#: seconds before an idle kernel with no browser connected is reclaimed (classroom.DEFAULT_RECLAIM_AFTER)
DEFAULT_RECLAIM_AFTER = 600


def default_kernel_mode(platform: str | None = None) -> str:
    """``"fork"`` on Linux (kernels forked from one model server), ``"plain"`` elsewhere (forking a
    process that loaded torch is not safe on macOS, and Windows has no fork).

    >>> default_kernel_mode("linux"), default_kernel_mode("darwin")
    ('fork', 'plain')
    """
    import sys

    return "fork" if (platform or sys.platform).startswith("linux") else "plain"


def app_from_environment():
    """The :class:`~pandas_nb.demo.app.DemoApp` for the models in ``$PANDAS_NB_DEMO_MODELS``
    (comma-separated; default all that have a checkpoint and a gallery) saving under
    ``$PANDAS_NB_DEMO_OUT`` (default ``./demo_output``)."""
    from .app import DemoApp  # torch and the widgets: only in the kernel, not for `pandas-nb demo --help`

    names = [s for s in os.environ.get(ENV_MODELS, "").split(",") if s]
    return DemoApp(names or None, out_dir=os.environ.get(ENV_OUT, "demo_output"))


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``pandas-nb demo``."""
    p.add_argument("--models", nargs="+", default=None,
                   help="shipped model names to offer (default: every model with a gallery, e.g. hand body face)")
    p.add_argument("--out", type=Path, default=Path("demo_output"),
                   help="folder the page saves masks and frames into (default ./demo_output)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT})")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only); any other needs a token")
    p.add_argument("--network", action="store_true",
                   help="serve the local network (listen on 0.0.0.0) with a token, for a classroom")
    p.add_argument("--token", default=None,
                   help="access token; generated when serving a network and none is given")
    p.add_argument("--no-browser", action="store_true", help="do not open a web browser")
    p.add_argument("--class-size", type=int, default=DEFAULT_CLASS_SIZE, metavar="N",
                   help=f"pages served at once; their kernels start with the server, and a student beyond them "
                        f"sees a waiting page (default {DEFAULT_CLASS_SIZE}; the README says how many a machine serves)")
    p.add_argument("--kernels", choices=("fork", "plain"), default=default_kernel_mode(),
                   help="fork: every kernel is forked from one model server that loaded torch and the models once "
                        "(shared memory; default on Linux); plain: every kernel loads them itself")
    p.add_argument("--reclaim-after", type=int, default=DEFAULT_RECLAIM_AFTER, metavar="SECONDS",
                   help=f"seconds after which a kernel idle with no browser connected (a tab closed without notice) "
                        f"is stopped and its place given back (default {DEFAULT_RECLAIM_AFTER})")


def server_settings(host: str = "127.0.0.1", network: bool = False, token: str | None = None) -> tuple[str, str]:
    """The address and token to serve with.

    Loopback addresses need no token (``token=None`` gives none); any other address always gets
    one: the given token, or a new random one.

    Returns:
        ``(host, token)``; token ``""`` means none.

    Raises:
        ValueError: ``network`` together with another ``host`` than the default, an empty token for
            a non-loopback address, or a token with spaces.

    >>> server_settings()
    ('127.0.0.1', '')
    >>> host, token = server_settings(network=True)
    >>> host, len(token) >= 32
    ('0.0.0.0', True)
    """
    if network and host not in ("127.0.0.1", "0.0.0.0"):
        raise ValueError(f"--network listens on 0.0.0.0; it cannot be combined with --host {host}")
    host = "0.0.0.0" if network else str(host).strip()
    if not host:
        raise ValueError("--host is empty: give an address such as 127.0.0.1")
    if token is not None and (token != token.strip() or any(c.isspace() for c in token)):
        raise ValueError("the token must not contain spaces")
    if host in LOOPBACK:
        return host, token or ""
    if token == "":
        raise ValueError(f"serving on {host} is reachable from other machines and needs a token; "
                         "leave --token out to get a generated one")
    return host, token or secrets.token_urlsafe(24)


def voila_argv(host: str, port: int, token: str, open_browser: bool = False) -> list[str]:
    """Voilà's command-line arguments for the demo notebook (one port, no retries, no tracebacks)."""
    if not 0 < int(port) < 65536:
        raise ValueError(f"--port must be in 1..65535, got {port}")
    argv = [str(NOTEBOOK), f"--port={int(port)}", "--Voila.port_retries=0", f"--Voila.ip={host}",
            "--template=pandas-nb", f"--Voila.token={token}", "--VoilaConfiguration.show_tracebacks=False"]
    if not open_browser:
        argv.append("--no-browser")
    return argv


def classroom_argv(class_size: int, reclaim_after: int, fork: bool, ipc: bool | None = None) -> list[str]:
    """Voilà's arguments for a class: ``class_size`` preheated kernels, reclaiming idle kernels that
    have no browser connected after ``reclaim_after`` seconds, the fork-mode kernel command, and
    kernels on Unix sockets instead of TCP ports (``ipc``; default: on Linux).

    >>> classroom_argv(30, 600, True, ipc=True)[:3]
    ['--VoilaConfiguration.preheat_kernel=True', '--VoilaConfiguration.default_pool_size=30', '--KernelManager.transport=ipc']
    """
    import sys

    if ipc is None:
        ipc = sys.platform.startswith("linux")
    if int(class_size) < 1:
        raise ValueError(f"--class-size must be >= 1, got {class_size}")
    if int(reclaim_after) < 10:
        raise ValueError(f"--reclaim-after must be >= 10 seconds, got {reclaim_after}")
    argv = ["--VoilaConfiguration.preheat_kernel=True", f"--VoilaConfiguration.default_pool_size={int(class_size)}",
            # kernels on Unix sockets: a class of kernels starting together on random TCP ports collide
            # ("Address already in use"), and the page of a kernel restarted on new ports never arrives
            *(["--KernelManager.transport=ipc"] if ipc else []),
            f"--MappingKernelManager.cull_idle_timeout={int(reclaim_after)}",
            f"--MappingKernelManager.cull_interval={min(60, int(reclaim_after))}",
            "--MappingKernelManager.cull_connected=False"]
    if fork:
        argv.append("--VoilaConfiguration.kernel_spec_manager_class="
                    "pandas_nb.demo.classroom.ClassroomKernelSpecManager")
    return argv


def _start_model_server(models, timeout=600):
    """Start :mod:`pandas_nb.demo.forkserver` on a private socket; returns (process, socket path,
    its folder) once it has loaded the models."""
    import subprocess
    import sys
    import tempfile
    import time

    folder = tempfile.mkdtemp(prefix="pandas_nb_demo_")          # mode 0700: this user only
    path = os.path.join(folder, "kernels.sock")
    proc = subprocess.Popen([sys.executable, "-m", "pandas_nb.demo.forkserver", "--socket", path,
                             "--models", ",".join(models)], stdout=subprocess.PIPE)
    t0 = time.monotonic()
    line = proc.stdout.readline()
    if line.strip() != b"ready":
        proc.kill()
        raise RuntimeError(f"the demo's model server did not start (exit status {proc.wait()}); see the messages above")
    print(f"pandas-nb demo: models loaded once for the class in {time.monotonic() - t0:.1f} s", flush=True)
    return proc, path, folder


def run_demo(args: argparse.Namespace) -> int:
    """The ``demo`` command: check the options, then run the Voilà server until interrupted."""
    from ..gallery import check_demo_models

    host, token = server_settings(args.host, args.network, args.token)
    models = check_demo_models(args.models)
    out = args.out.expanduser().resolve()
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    fork = args.kernels == "fork"
    argv = voila_argv(host, args.port, token, open_browser=not args.no_browser) + classroom_argv(
        args.class_size, args.reclaim_after, fork)
    os.environ[ENV_MODELS] = ",".join(models)
    os.environ[ENV_OUT] = str(out)
    # the kernel inherits this: a slider step is a small MLP on the masked faces, and OpenMP threads
    # that wait on cores busy with the browser and the server cost far more than they gain
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ["JUPYTER_PATH"] = os.pathsep.join([str(TEMPLATE_ROOT)] + (
        [os.environ["JUPYTER_PATH"]] if os.environ.get("JUPYTER_PATH") else []))
    shown = "<this machine's address>" if host == "0.0.0.0" else host
    url = f"http://{'[' + shown + ']' if ':' in shown else shown}:{args.port}/" + (f"?token={token}" if token else "")
    server = None
    try:
        if fork:
            server, socket_path, folder = _start_model_server(models)
            os.environ[ENV_SOCKET] = socket_path
        print(f"pandas-nb demo: models {', '.join(models)}; files are saved under {out}\n"
              f"a class of {args.class_size} ({args.kernels} kernels, started now; a student beyond them sees "
              f"a waiting page)\nopen {url}\n(stop with Ctrl-C)", flush=True)
        from .classroom import ClassroomVoila

        app = ClassroomVoila.instance()
        app.class_size, app.reclaim_after = int(args.class_size), int(args.reclaim_after)
        app.initialize(argv)
        app.start()
    finally:
        if server is not None:
            server.terminate()
            import shutil
            import subprocess

            try:
                server.wait(10)
            except subprocess.TimeoutExpired:
                server.kill()

            shutil.rmtree(folder, ignore_errors=True)
    return 0

