"""Serving a class: kernels started before the students arrive, a waiting page when the class is full.

``pandas-nb demo --class-size N`` serves at most N pages at once. At start the server fills a pool
of N kernels that have run the demo notebook already (Voilà's preheated kernels), so that a
student's page costs no import and no model loading; in fork mode these kernels are forked from the
model server of :mod:`pandas_nb.demo.forkserver` and share its memory. A student takes a ready
kernel from the pool. The pool is refilled only while pages in use plus kernels on standby stay
within N; when a page is closed (Voilà shuts its kernel down on the tab's ``beforeunload``) or its
kernel is reclaimed (idle and without a browser connected for ``--reclaim-after`` seconds), its
place returns to the pool.

A student who arrives when no kernel is ready gets, at once, a small waiting page that says why
(the kernels are still starting, or all N places are taken), for about how long, and that checks
``/pandas-nb/seats`` every two seconds and opens the demo by itself when a place is ready.

The pieces, each small: :class:`Seats` (the counts and the estimate of the wait, plain Python),
:func:`waiting_page` (its HTML), :func:`classroom_kernel_manager` (the capacity rules on top of
Voilà's kernel pool), :class:`ClassroomKernelSpecManager` (the kernel command in fork mode) and
:class:`ClassroomVoila` (Voilà with the two handlers).
"""
from __future__ import annotations

import asyncio
import html
import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

__all__ = ["DEFAULT_CLASS_SIZE", "DEFAULT_RECLAIM_AFTER", "ENV_SOCKET", "KERNEL_CLIENT", "SEATS_PATH", "Seats",
           "waiting_page", "class_size_for_memory", "classroom_kernel_manager", "ClassroomKernelSpecManager",
           "ClassroomVoila"]

#: pages served at once when --class-size is not given (a laptop: see the README's teacher section)
DEFAULT_CLASS_SIZE = 4
#: seconds a kernel may stay idle with no browser connected before its place is given back
DEFAULT_RECLAIM_AFTER = 600
#: environment variable that names the model server's socket (fork mode)
ENV_SOCKET = "PANDAS_NB_DEMO_ZYGOTE"
#: the kernel command of fork mode, run by path with ``python -S``
KERNEL_CLIENT = Path(__file__).resolve().parent / "_kernel_client.py"
#: the JSON status the waiting page polls
SEATS_PATH = "/pandas-nb/seats"
#: seconds a kernel takes to become ready before any has been measured
FIRST_GUESS_S = 10.0
#: seconds after which a kernel that started but has not run the notebook is given up and replaced
STUCK_AFTER_S = 300.0


@dataclass
class Seats:
    """The class's places at one moment.

    Attributes:
        capacity: pages served at once (``--class-size``).
        in_use: pages handed to students and still open.
        ready: kernels on standby that a new page can take now (started, and the notebook has run).
        starting: kernels on standby still starting or running the notebook.
        start_s: seconds one kernel takes to start (measured, or a first guess).
        started_s: seconds since the oldest kernel still starting began (0 when none).
        reclaim_after: seconds after which an idle kernel with no browser connected is reclaimed.
    """
    capacity: int
    in_use: int
    ready: int
    starting: int
    start_s: float = FIRST_GUESS_S
    started_s: float = 0.0
    reclaim_after: int = DEFAULT_RECLAIM_AFTER

    @property
    def full(self) -> bool:
        """True when every place is taken by an open page."""
        return self.in_use >= self.capacity

    def wait_s(self) -> float | None:
        """About how many seconds until a place is ready: 0 when one is; the rest of the oldest
        start when kernels are starting; None when every place is taken (it depends on a student
        leaving).

        >>> Seats(capacity=4, in_use=1, ready=3, starting=0).wait_s()
        0.0
        >>> Seats(capacity=4, in_use=0, ready=0, starting=4, start_s=12.0, started_s=5.0).wait_s()
        7.0
        >>> Seats(capacity=4, in_use=4, ready=0, starting=0).wait_s() is None
        True
        """
        if self.ready > 0:
            return 0.0
        if self.starting > 0:
            return max(1.0, round(self.start_s - self.started_s, 1))
        return None

    def message(self) -> str:
        """One sentence for the waiting page (plain text)."""
        wait = self.wait_s()
        if wait == 0:
            return "A place is ready: the demo opens now."
        if wait is not None:
            return (f"The demo is starting its kernels ({self.capacity - self.in_use - self.starting} of "
                    f"{self.capacity - self.in_use} ready): about {wait:.0f} s more.")
        return (f"All {self.capacity} places of this demo are taken. A place frees as soon as another student "
                f"closes the demo's tab, and a page left without a browser is closed after about "
                f"{max(1, round(self.reclaim_after / 60))} min; this page then opens the demo by itself. "
                "If many are waiting, ask the teacher to start a second server.")

    def as_json(self) -> dict:
        d = asdict(self)
        d.update(full=self.full, wait_s=self.wait_s(), message=self.message())
        return d


def waiting_page(seats: Seats, seats_url: str = SEATS_PATH, poll_s: float = 2.0) -> str:
    """The page a student gets when no kernel is ready: why, for about how long, and a script that
    asks ``seats_url`` every ``poll_s`` seconds and reloads the page when a place is ready. Loads
    nothing from another host, and names an empty icon (the browser would ask ``/favicon.ico``, which
    Voilà refuses with 403, an error in the console).

    >>> page = waiting_page(Seats(capacity=2, in_use=2, ready=0, starting=0))
    >>> 'id="pandas-nb-waiting"' in page and "All 2 places" in page
    True
    """
    msg = html.escape(seats.message())
    url = json.dumps(str(seats_url)).replace("<", "\\u003c")       # no "</script>" inside the script
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>PaNDaS demo: please wait</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<style>body{{font-family:sans-serif;max-width:40em;margin:4em auto;line-height:1.5;color:#222}}
#pandas-nb-waiting{{border-left:4px solid #1565c0;padding:0.5em 1em;background:#e3f2fd}}</style></head>
<body><h2>PaNDaS classroom demo</h2>
<div id="pandas-nb-waiting" data-full="{str(seats.full).lower()}"><b>Please wait.</b>
<span id="pandas-nb-waiting-message">{msg}</span></div>
<p><small>This page checks every {poll_s:g} s (last check: <span id="pandas-nb-checked">now</span>).</small></p>
<script>
(function() {{
  var url = {url} + window.location.search;
  function check() {{
    fetch(url, {{cache: "no-store", credentials: "same-origin"}}).then(function(r) {{ return r.json(); }})
      .then(function(s) {{
        document.getElementById("pandas-nb-checked").textContent = new Date().toLocaleTimeString();
        if (s.ready > 0) {{ window.location.reload(); return; }}
        document.getElementById("pandas-nb-waiting-message").textContent = s.message;
        setTimeout(check, {int(poll_s * 1000)});
      }}).catch(function() {{ setTimeout(check, {int(poll_s * 1000)}); }});
  }}
  setTimeout(check, {int(poll_s * 1000)});
}})();
</script></body></html>
"""


def class_size_for_memory(total_bytes: int, per_page_bytes: int, base_bytes: int, keep_free: float = 0.5) -> int:
    """How many pages fit in ``(1 - keep_free)`` of ``total_bytes``, given the server's own memory
    ``base_bytes`` and what each page adds (>= 1).

    >>> class_size_for_memory(8 << 30, 60 << 20, 600 << 20)
    58
    """
    if per_page_bytes <= 0:
        raise ValueError(f"per_page_bytes must be > 0, got {per_page_bytes}")
    room = (1.0 - keep_free) * total_bytes - base_bytes
    return max(1, int(room // per_page_bytes))


# ----------------------------------------------------------------------------- the kernel manager
def _has_run(task) -> bool:
    """A pool entry whose kernel has started and has run the notebook (Voila's render task is done)."""
    if not task.done() or task.cancelled() or task.exception() is not None:
        return False
    render = task.result()["task"]
    return render.done() and not render.cancelled() and render.exception() is None


def classroom_kernel_manager(base, class_size: int, reclaim_after: int = DEFAULT_RECLAIM_AFTER):
    """Voilà's pooled kernel manager class ``base`` with the class's capacity rules:

    - the pool holds ``class_size`` kernels at start, and is refilled only up to ``class_size``
      minus the pages in use;
    - a page takes a kernel that has started (the longest started first), never one still starting;
    - a shut-down or reclaimed kernel gives its place back and the pool is refilled;
    - :meth:`seats` gives the counts for the waiting page.
    """
    class_size = int(class_size)
    if class_size < 1:
        raise ValueError(f"--class-size must be >= 1, got {class_size}")

    class ClassroomKernelManager(base):
        capacity = class_size

        def _classroom(self):
            d = self.__dict__
            if "_handed_out" not in d:
                d["_handed_out"], d["_queued_at"], d["_start_times"], d["_taking"] = set(), {}, [], 0
            return d

        def fill_if_needed(self, delay=None, notebook_name=None, extra_kernel_env_variables={}, **kwargs):
            st = self._classroom()
            pool = self._pools.get(notebook_name, [])
            target = max(0, self.capacity - len(st["_handed_out"]) - st["_taking"])
            self.kernel_pools_config = {"default": {"pool_size": target,
                                                    "kernel_env_variables": self.default_env_variables}}
            before = set(map(id, pool))
            super().fill_if_needed(delay, notebook_name, extra_kernel_env_variables, **kwargs)
            now = time.monotonic() + (delay if delay is not None else self.fill_delay)
            for task in self._pools.get(notebook_name, []):
                if id(task) not in before:
                    st["_queued_at"][id(task)] = now
                    task.add_done_callback(self._record_start)

        def _record_start(self, task):
            st = self._classroom()
            t0 = st["_queued_at"].pop(id(task), None)
            if t0 is not None and not task.cancelled() and task.exception() is None:
                st["_start_times"].append(time.monotonic() - t0)
                del st["_start_times"][:-10]

        async def get_rendered_notebook(self, notebook_name, extra_kernel_env_variables={}, **kwargs):
            pool = self._pools.get(notebook_name, [])
            # ready ones first (the notebook has run), then those started, then those starting
            pool.sort(key=lambda t: 0 if _has_run(t) else 1 if t.done() else 2)
            st = self._classroom()
            st["_taking"] += 1                  # this page's kernel is no longer a place to refill
            try:
                render_task, cache, kernel_id = await super().get_rendered_notebook(
                    notebook_name, extra_kernel_env_variables, **kwargs)
                st["_handed_out"].add(kernel_id)
            finally:
                st["_taking"] -= 1
            return render_task, cache, kernel_id

        async def shutdown_kernel(self, kernel_id, *args, **kwargs):
            try:
                return await super().shutdown_kernel(kernel_id, *args, **kwargs)
            finally:
                st = self._classroom()
                st["_handed_out"].discard(kernel_id)
                if self.notebook_path is not None and self._pools and not st.get("_closing"):
                    self.fill_if_needed(notebook_name=self.notebook_path)

        async def shutdown_all(self, *args, **kwargs):
            self._classroom()["_closing"] = True        # the server stops: start no kernel in their place
            return await super().shutdown_all(*args, **kwargs)

        def _replace_stuck(self, pool, notebook_name):
            """Give up the kernels that started STUCK_AFTER_S ago and still have not run the notebook
            (a kernel that died and was restarted leaves its page waiting for ever): shut them down,
            which starts others in their place."""
            st = self._classroom()
            seen = st.setdefault("_started_at", {})
            now = time.monotonic()
            for t in list(pool):
                if not t.done() or t.cancelled() or t.exception() is not None or _has_run(t):
                    seen.pop(id(t), None)
                    continue
                if now - seen.setdefault(id(t), now) > STUCK_AFTER_S:
                    seen.pop(id(t))
                    pool.remove(t)
                    content = t.result()
                    self.log.warning("pandas-nb demo: kernel %s has not run the notebook after %.0f s; replacing it",
                                     content["kernel_id"], STUCK_AFTER_S)
                    content["task"].cancel()
                    asyncio.ensure_future(self.shutdown_kernel(content["kernel_id"], now=True))

        def seats(self, notebook_name=None) -> Seats:
            st = self._classroom()
            notebook_name = notebook_name or self.notebook_path
            alive = set(self.list_kernel_ids())
            st["_handed_out"] &= alive
            pool = self._pools.get(notebook_name, [])
            failed = [t for t in pool if t.done() and (t.cancelled() or t.exception() is not None)]
            if failed:                          # a kernel that did not start: its place is started again
                for t in failed:
                    self.log.warning("pandas-nb demo: a kernel of the pool did not start: %r",
                                     None if t.cancelled() else t.exception())
                    pool.remove(t)
                self.fill_if_needed(notebook_name=notebook_name)
            self._replace_stuck(pool, notebook_name)
            ready = sum(1 for t in pool if _has_run(t))
            starting = sum(1 for t in pool if not t.done() or (not t.cancelled() and t.exception() is None
                                                                and not _has_run(t)))
            now = time.monotonic()
            waiting = [max(0.0, now - st["_queued_at"][id(t)]) for t in pool if not t.done() and id(t) in st["_queued_at"]]
            times = st["_start_times"]
            return Seats(capacity=self.capacity, in_use=len(st["_handed_out"]), ready=ready, starting=starting,
                         start_s=round(sorted(times)[len(times) // 2], 1) if times else FIRST_GUESS_S,
                         started_s=round(max(waiting, default=0.0), 1), reclaim_after=reclaim_after)

    return ClassroomKernelManager


# ----------------------------------------------------------------------------- the kernel command
def _kernel_spec_manager_base():
    from jupyter_client.kernelspec import KernelSpecManager

    return KernelSpecManager


class ClassroomKernelSpecManager(_kernel_spec_manager_base()):
    """The usual kernel specs, except that with a model server running (``$PANDAS_NB_DEMO_ZYGOTE``
    set) every Python kernel is asked for through ``_kernel_client.py``, which gets a kernel forked
    from the model server (:mod:`pandas_nb.demo.forkserver`)."""

    def get_kernel_spec(self, kernel_name):
        spec = super().get_kernel_spec(kernel_name)
        socket_path = os.environ.get(ENV_SOCKET)
        if socket_path and spec.language.lower() == "python":
            spec.argv = [sys.executable, "-S", str(KERNEL_CLIENT), "-f", "{connection_file}"]
            spec.env = {**spec.env, ENV_SOCKET: socket_path}
            spec.interrupt_mode = "signal"
        return spec


# ----------------------------------------------------------------------------- the server
def _voila_app():
    from voila.app import Voila

    return Voila


class ClassroomVoila(_voila_app()):
    """Voilà with the class's capacity rules (set :attr:`class_size` and :attr:`reclaim_after`
    before ``initialize``): preheated kernels, :func:`classroom_kernel_manager`, the waiting page
    and ``/pandas-nb/seats``."""

    class_size = DEFAULT_CLASS_SIZE
    reclaim_after = DEFAULT_RECLAIM_AFTER

    def init_settings(self):
        import voila.app as voila_app

        factory = voila_app.voila_kernel_manager_factory
        size, reclaim = self.class_size, self.reclaim_after

        def classroom_factory(*args, **kwargs):
            return classroom_kernel_manager(factory(*args, **kwargs), size, reclaim)

        voila_app.voila_kernel_manager_factory = classroom_factory   # only while Voilà builds its manager
        try:
            return super().init_settings()
        finally:
            voila_app.voila_kernel_manager_factory = factory

    def init_handlers(self):
        from jupyter_server.utils import url_path_join

        handlers = list(super().init_handlers())
        page = url_path_join(self.server_url, r"/(.*)")
        at = [i for i, h in enumerate(handlers) if h[0] == page]
        if not at:
            raise RuntimeError("this Voila version has no single-notebook handler to wrap")
        # the page handler matches every path: it stays last, in Voila's own handler's place
        handlers[at[0]] = (page, ClassroomPageHandler, handlers[at[0]][2])
        return [(url_path_join(self.server_url, SEATS_PATH), SeatsHandler)] + handlers


def _authenticated(method):
    import tornado.web

    return tornado.web.authenticated(method)


def _page_handler_base():
    from voila.tornado.handler import TornadoVoilaHandler

    return TornadoVoilaHandler


def _seats(handler):
    seats = getattr(handler.kernel_manager, "seats", None)
    return seats(handler.notebook_path if hasattr(handler, "notebook_path") else None) if seats else None


class ClassroomPageHandler(_page_handler_base()):
    """The demo page when a kernel is ready, otherwise the waiting page (status 200, at once)."""

    @_authenticated
    async def get(self, path=None):
        if not path:
            seats = _seats(self)
            if seats is not None and seats.ready == 0:
                self.set_header("Content-Type", "text/html")
                self.set_header("Cache-Control", "no-cache, no-store, must-revalidate")
                self.log.info("pandas-nb demo: no kernel ready (%d of %d places in use): waiting page",
                              seats.in_use, seats.capacity)
                self.finish(waiting_page(seats, self.base_url.rstrip("/") + SEATS_PATH))
                return
            # the page shuts its kernel down on `beforeunload` with a POST that carries the _xsrf
            # cookie; a preheated page is rendered without a request, so set the cookie here
            self.xsrf_token  # noqa: B018 (tornado sets the cookie when the token is read)
        await super().get(path)


def _api_handler_base():
    from jupyter_server.base.handlers import APIHandler

    return APIHandler


class SeatsHandler(_api_handler_base()):
    """``GET /pandas-nb/seats``: :meth:`Seats.as_json` of the class now."""

    @_authenticated
    def get(self):
        seats = self.kernel_manager.seats() if hasattr(self.kernel_manager, "seats") else None
        self.set_header("Content-Type", "application/json")
        self.set_header("Cache-Control", "no-cache, no-store, must-revalidate")
        self.finish(json.dumps(seats.as_json() if seats else {}))
