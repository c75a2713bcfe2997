"""A class at once: N students open the classroom demo together; time to a working page, server memory.

Starts the demo the way the README's teacher section says (``bash scripts/demo.sh --network
--class-size C``, with a token, this interpreter as ``PANDAS_NB_PYTHON``), waits until its C
kernels are ready (the teacher starts the server before the students arrive; that time is
reported), then opens N light clients at the same moment. Each client

1. GETs the page (``/?token=...``) and reads it to the end;
2. if it is the waiting page (``id="pandas-nb-waiting"``), counts as *waiting* and stops there;
3. otherwise opens the page's kernel websocket, asks the widget manager's control comm for every
   widget's state (``request_states``, what the browser's widget manager does) and stops when the
   reply has arrived with the four 3D views (four pythreejs ``RendererModel`` states): a *working*
   page, its widget state received and its views ready to draw.

It reports each student's seconds from the start of the GET to a working page (median and max) or
to the waiting page, and the server's peak memory while the clients ran and after its kernels were
ready: the sum of the resident sizes (RSS) of the server's process tree, and the sum of their
proportional set sizes (PSS, from ``/proc/PID/smaps_rollup``, which splits each shared page between
the processes that share it: the memory the tree really holds). Forked kernels share most of their
pages, so their RSS sum counts the shared part once per kernel.

``--steps K``: once its page works, each client moves the t slider K times, one after the other
(each a new frame to decode), all clients at once, and the benchmark reports the seconds from
each move to the new frame's locality line (median, 90th percentile, max): the class interacting.

``--arrive-at-start`` opens the clients as soon as the server listens, before its kernels are
ready: those that get the waiting page do what its script does (ask ``/pandas-nb/seats`` every
2 s, load the page again when a place is ready), and their time includes that wait.

``--browsers K`` instead opens K pages in headless Chromium at once, times them to four drawn 3D
views (screenshots in ``artifacts/demo_class/``), then leaves the pages and times the return of
their places. Pages beyond the class size get the waiting page; the benchmark then times how long
after the others left it took to open the demo by itself. The server's log goes to ``artifacts/demo_class/`` too::

    python benchmarks/bench_demo_class.py --students 30 [--class-size 30] [--kernels fork|plain] [--arrive-at-start] [--json OUT]
    python benchmarks/bench_demo_class.py --browsers 3 --class-size 4

The machine's load average is printed: other work on the cores slows everything.
"""
from __future__ import annotations

import argparse
import asyncio
import html
import json
import os
import secrets
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
VIEWS = ("mask", "interp", "target", "mix")


def _browser_fixtures():
    """The tests' browser plumbing (``tests/_browser_fixtures.py``), loaded from its file."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_browser_fixtures", REPO / "tests" / "_browser_fixtures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ----------------------------------------------------------------------------- memory
def _rollup(pid):
    """{'Rss': kB, 'Pss': kB, 'Uss': kB} of one process (empty when it is gone); USS is its private
    pages, what it alone holds."""
    out = {}
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                key, _, rest = line.partition(":")
                if key in ("Rss", "Pss", "Private_Clean", "Private_Dirty"):
                    out[key] = int(rest.split()[0])
        out["Uss"] = out.pop("Private_Clean", 0) + out.pop("Private_Dirty", 0)
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        pass
    return out


def tree_memory(pid):
    """(processes, RSS bytes, PSS bytes) summed over process ``pid`` and its descendants."""
    import psutil

    try:
        root = psutil.Process(pid)
        procs = [root] + root.children(recursive=True)
    except psutil.NoSuchProcess:
        return 0, 0, 0
    rss = pss = 0
    for p in procs:
        r = _rollup(p.pid)
        rss += r.get("Rss", 0)
        pss += r.get("Pss", 0)
    return len(procs), rss * 1024, pss * 1024


def _role(proc, root):
    cmd = " ".join(proc.cmdline())
    if proc.pid == root:
        return "server"
    parent = proc.parent()
    if "ipykernel" in cmd or (parent is not None and "pandas_nb.demo.forkserver" in " ".join(parent.cmdline())):
        return "kernels"            # a forked kernel keeps the model server's command line
    if "pandas_nb.demo.forkserver" in cmd:
        return "model server"
    if "_kernel_client.py" in cmd:
        return "kernel clients"
    return "other"


def memory_by_role(pid):
    """{role: {"n", "rss_mb", "pss_mb", "uss_mb"}} over the server's process tree: the server, the model server,
    the kernels, the kernel clients of fork mode."""
    import psutil

    out = {}
    try:
        root = psutil.Process(pid)
        procs = [root] + root.children(recursive=True)
    except psutil.NoSuchProcess:
        return out
    for p in procs:
        try:
            role = _role(p, pid)
        except psutil.Error:
            continue
        r = _rollup(p.pid)
        d = out.setdefault(role, {"n": 0, "rss_mb": 0.0, "pss_mb": 0.0, "uss_mb": 0.0})
        d["n"] += 1
        for key in ("Rss", "Pss", "Uss"):
            d[f"{key.lower()}_mb"] = round(d[f"{key.lower()}_mb"] + r.get(key, 0) / 1024, 1)
    return out


class MemorySampler(threading.Thread):
    """Samples :func:`tree_memory` every ``every`` seconds; keeps the peaks."""

    def __init__(self, pid, every=0.25):
        super().__init__(daemon=True)
        self.pid, self.every = pid, every
        self.peak = {"procs": 0, "rss": 0, "pss": 0}
        self._halt = threading.Event()

    def run(self):
        while not self._halt.is_set():
            n, rss, pss = tree_memory(self.pid)
            self.peak = {"procs": max(self.peak["procs"], n), "rss": max(self.peak["rss"], rss),
                         "pss": max(self.peak["pss"], pss)}
            self._halt.wait(self.every)

    def stop(self):
        self._halt.set()
        self.join()
        return self.peak


# ----------------------------------------------------------------------------- the server
def start_server(home, class_size, kernels, port, token, models=None, extra=()):
    """``bash scripts/demo.sh --network`` as the README says; returns the process."""
    bf = _browser_fixtures()
    env = bf.jupyter_env(Path(home) / "jupyter")
    env["PANDAS_NB_PYTHON"] = sys.executable
    env.setdefault("OMP_NUM_THREADS", "1")
    cmd = ["bash", str(REPO / "scripts" / "demo.sh"), "--network", "--token", token, "--no-browser", "--port",
           str(port), "--class-size", str(class_size), "--kernels", kernels, "--out", str(Path(home) / "out")]
    if models:
        cmd += ["--models", *models]
    cmd += list(extra)
    log = open(Path(home) / "server.log", "ab")
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=str(home), start_new_session=True)


def seats(port, token):
    import urllib.request

    with urllib.request.urlopen(f"http://127.0.0.1:{port}/pandas-nb/seats?token={token}", timeout=10) as r:
        return json.loads(r.read())


def wait_ready(proc, port, token, class_size, timeout, log):
    """Seconds until every kernel of the class is ready."""
    t0 = time.time()
    while True:
        if proc.poll() is not None:
            raise RuntimeError("the demo server ended:\n" + Path(log).read_text()[-3000:])
        if time.time() - t0 > timeout:
            raise RuntimeError(f"the class's kernels were not ready after {timeout} s:\n"
                               + Path(log).read_text()[-3000:])
        try:
            s = seats(port, token)
            if s.get("ready", 0) >= class_size:
                return time.time() - t0
        except OSError:
            pass
        time.sleep(0.25)


# ----------------------------------------------------------------------------- a light client
#: the websocket protocol JupyterLab's front end (and Voila's) speaks: no JSON re-encoding on the server
WS_PROTOCOL = "v1.kernel.websocket.jupyter.org"


def _decode_ws(message):
    """A ``v1.kernel.websocket.jupyter.org`` frame as ``(channel, msg_type, content)``: 8-byte
    little-endian offset count and offsets, then the channel and header, parent header, metadata,
    content, buffers."""
    n = int.from_bytes(message[:8], "little")
    offsets = [int.from_bytes(message[8 * (i + 1):8 * (i + 2)], "little") for i in range(n)]
    parts = [message[offsets[i]:offsets[i + 1]] for i in range(n - 1)]
    return parts[0].decode(), json.loads(parts[1])["msg_type"], json.loads(parts[4])


def _msg(msg_type, content, session, channel="shell", metadata=None):
    """A message to the kernel in the same framing."""
    header = {"msg_id": uuid.uuid4().hex, "msg_type": msg_type, "session": session, "username": "student",
              "version": "5.3", "date": ""}
    parts = [json.dumps(x).encode() for x in (header, {}, metadata or {}, content)]
    chan = channel.encode()
    offsets = [8 * (1 + 1 + len(parts) + 1)]
    offsets.append(offsets[-1] + len(chan))
    for part in parts:
        offsets.append(offsets[-1] + len(part))
    return b"".join([len(offsets).to_bytes(8, "little"), *(o.to_bytes(8, "little") for o in offsets), chan, *parts])


async def _slider_steps(ws, session, slider_id, steps, deadline):
    """Move the t slider to ``steps`` new values, one after the other as a student dragging it
    would; for each, the seconds until the kernel has sent the new frame's locality line (the last
    thing it updates after decoding the frame)."""
    times = []
    for k in range(steps):
        value = round((k % 20) / 20, 2)           # 0.00, 0.05, ...: each a new frame to decode
        t1 = time.time()
        ws.write_message(_msg("comm_msg", {"comm_id": slider_id, "data": {
            "method": "update", "state": {"value": value}, "buffer_paths": []}}, session), binary=True)
        while time.time() < deadline:
            m = await asyncio.wait_for(ws.read_message(), deadline - time.time())
            if m is None:
                return times
            _, msg_type, content = _decode_ws(m)
            text = content.get("data", {}).get("state", {}).get("value")
            if msg_type == "comm_msg" and isinstance(text, str) and "inside: mean" in text:
                times.append(round(time.time() - t1, 4))
                break
    return times


async def student(port, token, timeout, follow_waiting=False, steps=0):
    """One light client (see the module docstring); a dict of what it saw. With ``follow_waiting``
    a client that gets the waiting page does what its script does: asks ``/pandas-nb/seats`` every
    2 s and loads the page again once a place is ready (``waited_s``: seconds on the waiting page)."""
    import re

    from tornado.httpclient import AsyncHTTPClient, HTTPRequest
    from tornado.websocket import websocket_connect

    t0 = time.time()
    out = {"status": "failed"}
    try:
        while True:
            r = await AsyncHTTPClient().fetch(HTTPRequest(f"http://127.0.0.1:{port}/?token={token}",
                                                          request_timeout=timeout, connect_timeout=timeout,
                                                          follow_redirects=False), raise_error=False)
            if r.code != 200:
                return {"status": "failed", "error": f"HTTP {r.code} to {r.headers.get('Location')}"}
            body = r.body.decode()
            out.setdefault("html_s", time.time() - t0)
            if 'id="pandas-nb-waiting"' not in body:
                break
            msg = re.search(r'id="pandas-nb-waiting-message">([^<]*)<', body)
            out.setdefault("message", html.unescape(msg.group(1)) if msg else "")
            if not follow_waiting or time.time() - t0 > timeout:
                return {**out, "status": "waiting"}
            while time.time() - t0 < timeout:
                await asyncio.sleep(2.0)
                s = await AsyncHTTPClient().fetch(f"http://127.0.0.1:{port}/pandas-nb/seats?token={token}")
                if json.loads(s.body)["ready"] > 0:
                    break
            out["waited_s"] = time.time() - t0
        kernel = re.search(r'"kernelId": "([0-9a-f-]+)"', body)
        if not kernel:
            out["error"] = "no kernel id in the page"
            return out
        session = uuid.uuid4().hex
        cookie = "; ".join(c.split(";")[0] for c in r.headers.get_list("Set-Cookie"))   # as a browser would
        ws = await websocket_connect(HTTPRequest(f"ws://127.0.0.1:{port}/api/kernels/{kernel.group(1)}/channels"
                                                 f"?session_id={session}", headers={"Cookie": cookie},
                                                 connect_timeout=timeout), max_message_size=1 << 30,
                                     subprotocols=[WS_PROTOCOL])
        comm_id = uuid.uuid4().hex
        ws.write_message(_msg("comm_open", {"comm_id": comm_id, "target_name": "jupyter.widget.control",
                                            "data": {}}, session, metadata={"version": "1.0.0"}), binary=True)
        ws.write_message(_msg("comm_msg", {"comm_id": comm_id, "data": {"method": "request_states"}}, session),
                         binary=True)
        deadline = t0 + timeout
        while time.time() < deadline:
            m = await asyncio.wait_for(ws.read_message(), deadline - time.time())
            if m is None:
                out["error"] = "the kernel websocket closed"
                break
            _, msg_type, content = _decode_ws(m)
            data = content.get("data", {})
            if msg_type == "comm_msg" and data.get("method") == "update_states":
                states = data.get("states", {})
                renderers = sum(1 for s in states.values() if s.get("state", {}).get("_model_name") == "RendererModel")
                out.update(status="working" if renderers >= 4 else "incomplete", working_s=time.time() - t0,
                           widgets=len(states), renderers=renderers, bytes=len(json.dumps(states)))
                if steps:
                    slider = [k for k, v in states.items() if v.get("model_name") == "FloatSliderModel"
                              and v.get("state", {}).get("description") == "t"]
                    out["step_s"] = await _slider_steps(ws, session, slider[0], steps, deadline) if slider else []
                break
        out["ws"] = ws
    except Exception as err:       # a failed student is reported with the reason, not raised
        out["error"] = f"{type(err).__name__}: {err}"
    return out


async def a_class(port, token, n, timeout, follow_waiting=False, steps=0):
    results = await asyncio.gather(*(student(port, token, timeout, follow_waiting, steps) for _ in range(n)))
    for r in results:
        ws = r.pop("ws", None)
        if ws is not None:
            ws.close()
    return results


# ----------------------------------------------------------------------------- browsers
def browsers(port, token, k, timeout, out_dir):
    """K headless Chromium pages opened at once; seconds to four drawn 3D views for each."""
    from playwright.sync_api import sync_playwright

    bf = _browser_fixtures()
    exe = bf.chromium()
    if exe is None:
        raise SystemExit("chromium not found (apt-get install -y chromium)")
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    with sync_playwright() as pw:
        b = bf.launch(pw, exe)
        pages = [b.new_page(viewport={"width": 1400, "height": 1200}) for _ in range(k)]
        t0 = time.time()
        for p in pages:
            p.goto(f"http://127.0.0.1:{port}/?token={token}", wait_until="commit")
        waiting = []
        for i, p in enumerate(pages):
            drawn = {}
            try:
                p.wait_for_selector(".pandas-nb-demo-mix-view canvas, #pandas-nb-waiting", timeout=timeout * 1000)
                if p.locator("#pandas-nb-waiting").count():
                    p.screenshot(path=str(out_dir / f"waiting_{i}.png"))
                    rows.append({"page": i, "waiting_page_s": round(time.time() - t0, 2),
                                 "message": p.locator("#pandas-nb-waiting-message").inner_text()})
                    waiting.append((i, p))
                    continue
                while time.time() - t0 < timeout:
                    for n in VIEWS:
                        if n not in drawn:
                            el = p.locator(f".pandas-nb-demo-{n}-view div.jupyter-widget.jupyter-threejs").first
                            frac = bf.drawn_fraction(bf.pixels(el.screenshot()))
                            if frac > bf.DRAWN_FRACTION:
                                drawn[n] = round(frac, 3)
                    if len(drawn) == len(VIEWS):
                        break
                    p.wait_for_timeout(100)
            except Exception as err:       # reported per page
                rows.append({"page": i, "error": f"{type(err).__name__}: {err}"})
                continue
            p.screenshot(path=str(out_dir / f"student_{i}.png"), full_page=True)
            rows.append({"page": i, "all_views_drawn_s": round(time.time() - t0, 2), "drawn_fraction": drawn})
        in_use = seats(port, token)["in_use"]
        t1 = time.time()
        for p in [p for p in pages if all(p is not w for _, w in waiting)]:
            # the student leaves: the page's beforeunload beacon asks Voila to shut its kernel down
            # (Playwright's page.close() loses that beacon in headless Chromium, leaving does not)
            p.goto("about:blank")
            p.close()
        while time.time() - t1 < 30 and seats(port, token)["in_use"] > 0:
            time.sleep(0.2)
        left = seats(port, token)
        rows.append({"in_use_before_closing": in_use, "in_use_after_closing": left["in_use"],
                     "released_s": round(time.time() - t1, 2), "ready_after_closing": left["ready"]})
        for i, p in waiting:                         # the waiting page opens the demo by itself
            try:
                p.wait_for_selector(".pandas-nb-demo-mix-view canvas", timeout=timeout * 1000)
                p.screenshot(path=str(out_dir / f"after_waiting_{i}.png"))
                rows.append({"page": i, "demo_opened_after_places_freed_s": round(time.time() - t1, 2)})
            except Exception as err:       # reported per page
                rows.append({"page": i, "error": f"{type(err).__name__}: {err}"})
        b.close()
    return rows


# ----------------------------------------------------------------------------- main
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--students", type=int, default=8, help="light clients opened at once")
    p.add_argument("--browsers", type=int, default=0, help="headless Chromium pages instead of light clients")
    p.add_argument("--class-size", type=int, default=30, help="--class-size of the server (default 30)")
    p.add_argument("--kernels", choices=("fork", "plain"), default="fork")
    p.add_argument("--models", nargs="+", default=None, help="--models of the server (default all)")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds a client waits at most")
    p.add_argument("--json", type=Path, default=None, help="write the numbers here")
    p.add_argument("--steps", type=int, default=0,
                   help="after its page works, each client moves the t slider this many times, waiting for each "
                        "new frame (all clients at once: the class interacting)")
    p.add_argument("--arrive-at-start", action="store_true",
                   help="open the clients as soon as the server listens, before its kernels are ready; a client "
                        "on the waiting page follows it (polls the seats, loads the page again)")
    a = p.parse_args(argv)
    bf = _browser_fixtures()
    token = secrets.token_urlsafe(24)
    port = bf.free_port()
    report = {"students": a.students, "browsers": a.browsers, "class_size": a.class_size, "kernels": a.kernels,
              "cores": os.cpu_count(), "load_before": round(os.getloadavg()[0], 2)}
    with tempfile.TemporaryDirectory() as home:
        t0 = time.time()
        proc = start_server(home, a.class_size, a.kernels, port, token, a.models)
        sampler = MemorySampler(proc.pid)
        sampler.start()
        try:
            if a.arrive_at_start:              # the students come in as the server starts listening
                while not bf.port_open(port):
                    if proc.poll() is not None or time.time() - t0 > 600:
                        raise RuntimeError("the demo server did not start:\n"
                                           + (Path(home) / "server.log").read_text()[-3000:])
                    time.sleep(0.05)
                report["listening_s"] = round(time.time() - t0, 2)
            else:
                report["class_ready_s"] = round(wait_ready(proc, port, token, a.class_size, 900,
                                                           Path(home) / "server.log"), 2)
                time.sleep(2.0)
            n, rss, pss = tree_memory(proc.pid)
            report["ready_memory"] = {"procs": n, "rss_gb": round(rss / 1e9, 3), "pss_gb": round(pss / 1e9, 3),
                                      "by_role": memory_by_role(proc.pid)}
            report["load_at_start"] = round(os.getloadavg()[0], 2)
            if a.browsers:
                report["pages"] = browsers(port, token, a.browsers, a.timeout, REPO / "artifacts" / "demo_class")
            else:
                rows = asyncio.run(a_class(port, token, a.students, a.timeout, follow_waiting=a.arrive_at_start,
                                           steps=a.steps))
                report["clients"] = [{k: (round(v, 2) if isinstance(v, float) else v) for k, v in r.items()}
                                     for r in rows]
                working = [r["working_s"] for r in rows if r["status"] == "working"]
                report["working"] = len(working)
                report["waiting"] = sum(r["status"] == "waiting" for r in rows)
                report["failed"] = len(rows) - len(working) - report["waiting"]
                if working:
                    report["working_s"] = {"median": round(statistics.median(working), 2),
                                           "max": round(max(working), 2)}
                steps = sorted(t for r in rows for t in r.get("step_s", []))
                if steps:
                    report["slider_step_s"] = {"n": len(steps), "median": round(statistics.median(steps), 3),
                                               "p90": round(steps[int(0.9 * (len(steps) - 1))], 3),
                                               "max": round(steps[-1], 3)}
                waited = [r["waited_s"] for r in rows if "waited_s" in r]
                if waited:
                    report["followed_waiting_page"] = {"n": len(waited), "max_waited_s": round(max(waited), 2)}
                    report["waiting_message"] = next(r["message"] for r in rows if "waited_s" in r)
                waits = [r["html_s"] for r in rows if r["status"] == "waiting"]
                if waits:
                    report["waiting_page_s"] = round(max(waits), 2)
                    report["waiting_message"] = next(r["message"] for r in rows if r["status"] == "waiting")
                time.sleep(1.0)
            report["end_memory_by_role"] = memory_by_role(proc.pid)
            peak = sampler.stop()
            report["peak_memory"] = {"procs": peak["procs"], "rss_gb": round(peak["rss"] / 1e9, 3),
                                     "pss_gb": round(peak["pss"] / 1e9, 3)}
            report["load_after"] = round(os.getloadavg()[0], 2)
            report["total_s"] = round(time.time() - t0, 1)
        finally:
            if sampler.is_alive():
                sampler.stop()
            bf.stop(proc)
            logs = REPO / "artifacts" / "demo_class"
            logs.mkdir(parents=True, exist_ok=True)
            kind = f"browsers{a.browsers}" if a.browsers else f"students{a.students}"
            (logs / f"server_{a.kernels}_class{a.class_size}_{kind}.log").write_bytes(
                (Path(home) / "server.log").read_bytes())
    text = json.dumps(report, indent=1)
    if a.json:
        a.json.write_text(text + "\n")
    summary = {k: v for k, v in report.items() if k not in ("clients",)}
    print(json.dumps(summary, indent=1))
    if report.get("clients"):
        bad = [r for r in report["clients"] if r["status"] not in ("working", "waiting")]
        for r in bad[:5]:
            print("not working:", r)


if __name__ == "__main__":
    main()
