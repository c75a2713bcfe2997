"""Serving a class with the demo (:mod:`pandas_nb.demo.classroom`, :mod:`pandas_nb.demo.forkserver`).

Fast tests: the seat counts and their messages, the waiting page, the options and Voilà's
arguments, and the capacity rules of the kernel pool on a stand-in for Voilà's pooled kernel
manager. Slow tests: a kernel forked from the model server (imports shared, interrupt, a killed
client takes its kernel along), and the server as ``bash scripts/demo.sh`` starts it with a class
of one: a student gets a working page, the next one the waiting page, and the place comes back
when the first page's kernel is reclaimed.
"""
from __future__ import annotations

import asyncio
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from pandas_nb import demo
from pandas_nb.demo import classroom
from pandas_nb.demo.classroom import Seats, classroom_kernel_manager, waiting_page

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# ----------------------------------------------------------------------------- seats and page
def test_seats_wait_and_message():
    starting = Seats(capacity=30, in_use=0, ready=0, starting=30, start_s=12.0, started_s=4.0)
    assert starting.wait_s() == 8.0 and not starting.full
    assert "starting its kernels (0 of 30 ready): about 8 s more" in starting.message()
    late = Seats(capacity=30, in_use=0, ready=0, starting=3, start_s=5.0, started_s=9.0)
    assert late.wait_s() == 1.0                  # never "0 s" or negative while still starting
    full = Seats(capacity=30, in_use=30, ready=0, starting=0, reclaim_after=300)
    assert full.full and full.wait_s() is None
    assert "All 30 places" in full.message() and "about 5 min" in full.message()
    d = full.as_json()
    assert d["full"] and d["wait_s"] is None and d["message"] == full.message()
    json.dumps(d)


def test_waiting_page_is_self_contained_and_polls():
    page = waiting_page(Seats(capacity=2, in_use=2, ready=0, starting=0), "/base/pandas-nb/seats", poll_s=2)
    assert 'id="pandas-nb-waiting"' in page and 'data-full="true"' in page
    assert '"/base/pandas-nb/seats"' in page and "setTimeout(check, 2000)" in page
    assert "window.location.reload()" in page
    assert '<link rel="icon" href="data:,">' in page            # no /favicon.ico request (a 403 from Voila)
    assert "http://" not in page and "https://" not in page          # nothing from another host
    tricky = Seats(capacity=1, in_use=1, ready=0, starting=0)
    assert "<script>alert" not in waiting_page(tricky, "</script><script>alert(1)</script>")


def test_class_size_for_memory():
    assert classroom.class_size_for_memory(24 << 30, 64 << 20, 1 << 30) == 176
    assert classroom.class_size_for_memory(1 << 30, 1 << 30, 1 << 30) == 1
    with pytest.raises(ValueError):
        classroom.class_size_for_memory(1 << 30, 0, 0)


# ----------------------------------------------------------------------------- options
def test_defaults_agree():
    # the command line keeps its own copies so that `pandas-nb demo --help` imports no Voila
    assert demo.DEFAULT_CLASS_SIZE == classroom.DEFAULT_CLASS_SIZE
    assert demo.DEFAULT_RECLAIM_AFTER == classroom.DEFAULT_RECLAIM_AFTER
    assert demo.ENV_SOCKET == classroom.ENV_SOCKET
    assert classroom.KERNEL_CLIENT.exists()


def test_class_options_parse():
    from pandas_nb.cli import build_parser

    a = build_parser().parse_args(["demo"])
    assert a.class_size == demo.DEFAULT_CLASS_SIZE and a.reclaim_after == demo.DEFAULT_RECLAIM_AFTER
    assert a.kernels == demo.default_kernel_mode()
    a = build_parser().parse_args(["demo", "--class-size", "30", "--kernels", "plain", "--reclaim-after", "120"])
    assert (a.class_size, a.kernels, a.reclaim_after) == (30, "plain", 120)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["demo", "--kernels", "threads"])


def test_classroom_argv():
    argv = demo.classroom_argv(30, 300, fork=True)
    assert "--VoilaConfiguration.preheat_kernel=True" in argv
    assert "--VoilaConfiguration.default_pool_size=30" in argv
    assert "--MappingKernelManager.cull_idle_timeout=300" in argv
    assert "--MappingKernelManager.cull_interval=60" in argv
    assert "--MappingKernelManager.cull_connected=False" in argv      # an open tab is never reclaimed
    assert any("ClassroomKernelSpecManager" in a for a in argv)
    assert demo.classroom_argv(4, 20, fork=False)[-2:] == ["--MappingKernelManager.cull_interval=20",
                                                            "--MappingKernelManager.cull_connected=False"]
    assert "--KernelManager.transport=ipc" not in demo.classroom_argv(4, 20, fork=False, ipc=False)
    assert ("--KernelManager.transport=ipc" in demo.classroom_argv(4, 20, fork=True)) == sys.platform.startswith("linux")
    for bad in [(0, 600), (4, 5)]:
        with pytest.raises(ValueError):
            demo.classroom_argv(*bad, fork=True)


def test_kernel_spec_manager_asks_the_model_server(monkeypatch):
    ksm = classroom.ClassroomKernelSpecManager()
    name = "python3"
    monkeypatch.delenv(classroom.ENV_SOCKET, raising=False)
    plain = ksm.get_kernel_spec(name)
    assert str(classroom.KERNEL_CLIENT) not in plain.argv
    monkeypatch.setenv(classroom.ENV_SOCKET, "/tmp/x.sock")
    fork = ksm.get_kernel_spec(name)
    assert fork.argv == [sys.executable, "-S", str(classroom.KERNEL_CLIENT), "-f", "{connection_file}"]
    assert fork.env[classroom.ENV_SOCKET] == "/tmp/x.sock"


# ----------------------------------------------------------------------------- the pool's rules
class FakePooledManager:
    """What :func:`classroom_kernel_manager` uses of Voila's pooled kernel manager: ``_pools`` of
    futures, ``kernel_pools_config``, ``fill_if_needed``, ``get_rendered_notebook``,
    ``shutdown_kernel``, ``list_kernel_ids``. Kernels start when :meth:`start` says so."""

    fill_delay = 0.0

    def __init__(self):
        self.notebook_path = "demo.ipynb"
        self.default_env_variables = {}
        self.kernel_pools_config = {}
        self._pools = {}
        self.pending = []
        self.renders = []
        self.alive = set()
        self.started = 0
        self.fill_if_needed(delay=0, notebook_name=self.notebook_path)

    def fill_if_needed(self, delay=None, notebook_name=None, extra_kernel_env_variables={}, **kwargs):
        pool = self._pools.setdefault(notebook_name, [])
        for _ in range(self.kernel_pools_config["default"]["pool_size"] - len(pool)):
            fut = asyncio.get_event_loop().create_future()
            pool.append(fut)
            self.pending.append(fut)

    def start(self, n=1, run=True):
        """Let ``n`` pending kernels finish starting (with ``run``: their notebook has run too)."""
        for fut in self.pending[:n]:
            done = asyncio.get_event_loop().create_future()
            if run:
                done.set_result(None)
            self.renders.append(done)
            kid = f"k{self.started}"
            self.started += 1
            self.alive.add(kid)
            fut.set_result({"task": done, "kernel_id": kid, "renderer": None})
        del self.pending[:n]

    async def get_rendered_notebook(self, notebook_name, extra_kernel_env_variables={}, **kwargs):
        content = await self._pools[notebook_name].pop(0)
        self.fill_if_needed(notebook_name=notebook_name)
        return content["task"], [], content["kernel_id"]

    async def shutdown_kernel(self, kernel_id, *args, **kwargs):
        self.alive.discard(kernel_id)

    def list_kernel_ids(self):
        return sorted(self.alive)

    class log:                                      # noqa: N801 (stands for a logger)
        warnings = []

        @classmethod
        def warning(cls, *args):
            cls.warnings.append(args)


def test_pool_stays_within_the_class():
    async def scenario():
        km = classroom_kernel_manager(FakePooledManager, 3, reclaim_after=120)()
        s = km.seats()
        assert (s.capacity, s.in_use, s.ready, s.starting) == (3, 0, 0, 3)
        assert s.wait_s() > 0 and s.reclaim_after == 120
        km.start(1)
        await asyncio.sleep(0)
        # the started kernel is taken even though it is not first in the pool
        km._pools["demo.ipynb"].reverse()
        _, _, first = await km.get_rendered_notebook("demo.ipynb")
        assert first == "k0"
        s = km.seats()
        assert (s.in_use, s.ready, s.starting) == (1, 0, 2), "taking a kernel must not start a fourth"
        km.start(2)
        await asyncio.sleep(0)
        for _ in range(2):
            await km.get_rendered_notebook("demo.ipynb")
        s = km.seats()
        assert s.full and (s.ready, s.starting) == (0, 0) and s.wait_s() is None
        await km.shutdown_kernel(first)              # a closed tab, or a reclaimed kernel
        s = km.seats()
        assert (s.in_use, s.starting) == (2, 1), "the place was not given back"
        km.start(1)
        await asyncio.sleep(0)
        assert km.seats().ready == 1
        km.alive.discard("k1")                       # a kernel that died on its own frees its place too
        assert km.seats().in_use == 1
        assert km.seats().start_s >= 0

    asyncio.run(scenario())


def test_a_kernel_is_ready_once_its_notebook_has_run_and_a_failed_one_is_replaced():
    async def scenario():
        km = classroom_kernel_manager(FakePooledManager, 2)()
        km.start(1, run=False)
        await asyncio.sleep(0)
        s = km.seats()
        assert (s.ready, s.starting) == (0, 2), "a kernel still running the notebook is not ready"
        km.renders[0].set_result(None)
        assert km.seats().ready == 1
        km.pending.pop(0).set_exception(RuntimeError("no kernel"))
        s = km.seats()
        assert (s.ready, s.starting) == (1, 1) and len(km._pools["demo.ipynb"]) == 2, "the failed place was not refilled"
        assert km.log.warnings

    asyncio.run(scenario())


def test_a_kernel_that_never_runs_the_notebook_is_replaced(monkeypatch):
    async def scenario():
        km = classroom_kernel_manager(FakePooledManager, 1)()
        km.start(1, run=False)
        await asyncio.sleep(0)
        assert km.seats().starting == 1 and km.alive == {"k0"}
        monkeypatch.setattr(classroom, "STUCK_AFTER_S", -1.0)
        km.seats()                                   # first seen started now
        km.seats()
        await asyncio.sleep(0)
        assert km.renders[0].cancelled() and km.alive == set(), "the stuck kernel was not shut down"
        s = km.seats()
        assert len(km._pools["demo.ipynb"]) == 1 and s.starting == 1, "no kernel was started in its place"

    asyncio.run(scenario())


def test_class_size_must_be_positive():
    with pytest.raises(ValueError, match="--class-size"):
        classroom_kernel_manager(FakePooledManager, 0)


# ----------------------------------------------------------------------------- slow: real kernels
def _bench():
    spec = importlib.util.spec_from_file_location("bench_demo_class",
                                                  os.path.join(REPO, "benchmarks", "bench_demo_class.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork mode is for Linux")
def test_forked_kernel_shares_the_models(tmp_path, monkeypatch):
    from jupyter_client import KernelManager

    sock = str(tmp_path / "k.sock")
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
    server = subprocess.Popen([sys.executable, "-m", "pandas_nb.demo.forkserver", "--socket", sock,
                               "--models", "hand"], stdout=subprocess.PIPE, env=env)
    km = None
    try:
        assert server.stdout.readline().strip() == b"ready"
        monkeypatch.setenv(classroom.ENV_SOCKET, sock)
        km = KernelManager(kernel_spec_manager=classroom.ClassroomKernelSpecManager(), kernel_name="python3")
        km.start_kernel(env=env)
        kc = km.client()
        kc.start_channels()
        kc.wait_for_ready(timeout=60)
        out = []
        code = ("import os, sys, comm; print(os.getppid(), 'torch' in sys.modules, "
                "'jupyter.widget.control' in comm.get_comm_manager().targets)")
        kc.execute_interactive(code, timeout=60, output_hook=lambda m: out.append(m["content"].get("text", "")))
        ppid, torch_loaded, targets = "".join(out).split()
        assert int(ppid) == server.pid and torch_loaded == "True" and targets == "True"
        kc.execute("import time; time.sleep(30)")
        time.sleep(1.0)
        km.interrupt_kernel()
        reply = kc.get_shell_msg(timeout=20)
        assert reply["content"]["status"] == "error" and reply["content"]["ename"] == "KeyboardInterrupt"
        kc.stop_channels()
        import psutil

        kernel = psutil.Process(server.pid).children()
        assert len(kernel) == 1
        km.provisioner.process.kill()               # the client killed outright: its kernel goes too
        psutil.wait_procs(kernel, timeout=10)
        assert not psutil.Process(server.pid).children()
    finally:
        if km is not None and km.has_kernel:
            km.shutdown_kernel(now=True)
        server.send_signal(signal.SIGTERM)
        assert server.wait(20) == 0


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_class_of_one_then_the_waiting_page(tmp_path):
    """``bash scripts/demo.sh --class-size 1``: the first student's page works (widget state with the
    four views arrives), the second gets the waiting page at once, and once the first page has gone
    (its websocket closed, its kernel reclaimed after --reclaim-after), a third student gets a
    working page."""
    bench = _bench()
    bf = bench._browser_fixtures()
    import secrets

    token = secrets.token_urlsafe(24)
    port = bf.free_port()
    env_extra = ["--reclaim-after", "10"]
    proc = bench.start_server(str(tmp_path), 1, demo.default_kernel_mode(), port, token, ["hand"], extra=env_extra)
    log = tmp_path / "server.log"
    try:
        bench.wait_ready(proc, port, token, 1, 240, log)

        async def clients():
            first = await bench.student(port, token, 60)
            second = await bench.student(port, token, 60)
            ws = first.pop("ws", None)
            if ws is not None:
                ws.close()                           # the tab goes away without a word
            return first, second

        first, second = asyncio.run(clients())
        assert first["status"] == "working", (first, log.read_text()[-3000:])
        assert first["renderers"] == 4
        assert second["status"] == "waiting" and second["html_s"] < 5, second
        assert "All 1 places" in second["message"]
        assert bench.seats(port, token)["full"]
        deadline = time.time() + 90                  # reclaimed: idle 10 s with no browser, checked every 10 s
        while time.time() < deadline and bench.seats(port, token)["ready"] < 1:
            time.sleep(1.0)
        assert bench.seats(port, token)["ready"] == 1, log.read_text()[-3000:]
        third = asyncio.run(bench.student(port, token, 60))
        third.pop("ws", None)
        assert third["status"] == "working", third
    finally:
        bf.stop(proc)
