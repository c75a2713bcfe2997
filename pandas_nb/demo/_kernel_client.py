"""The demo's kernel command in fork mode: ask the model server to fork a kernel, then stand for it.

Jupyter starts this file (by path, with ``python -S``: standard library only, a few MB) in place of
``python -m ipykernel_launcher``. It sends its arguments, environment, working folder and its
standard streams to the model server of :mod:`pandas_nb.demo.forkserver` (the Unix socket in
``$PANDAS_NB_DEMO_ZYGOTE``), which forks a kernel that already holds torch and the models. This
process then stays until that kernel ends and exits with its status, so that Jupyter can watch,
interrupt and stop it as usual: SIGINT, SIGTERM, SIGHUP and SIGQUIT are passed on to the kernel,
and when this process is killed outright the model server sees its socket close and kills the
kernel.
"""
import json
import os
import signal
import socket
import sys
import time

ENV_SOCKET = "PANDAS_NB_DEMO_ZYGOTE"


def main(argv):
    path = os.environ.get(ENV_SOCKET, "")
    if not path:
        sys.stderr.write(f"{__file__}: ${ENV_SOCKET} names no model server socket\n")
        return 2
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    deadline = time.monotonic() + 30
    while True:
        try:
            sock.connect(path)
            break
        except (FileNotFoundError, ConnectionRefusedError):
            if time.monotonic() > deadline:
                sys.stderr.write(f"{__file__}: no model server answers on {path}\n")
                return 2
            time.sleep(0.2)
    request = {"argv": list(argv), "env": dict(os.environ), "cwd": os.getcwd()}
    socket.send_fds(sock, [json.dumps(request).encode()], [0, 1, 2])
    reply = json.loads(sock.recv(65536) or b"{}")
    pid = reply.get("pid")
    if not pid:
        sys.stderr.write(f"{__file__}: the model server did not start a kernel: {reply}\n")
        return 2

    def forward(signum, _frame):
        try:
            os.kill(pid, signum)
        except ProcessLookupError:
            pass

    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):
        signal.signal(s, forward)
    while True:
        try:
            data = sock.recv(65536)
        except InterruptedError:
            continue
        if not data:                      # the model server went away: so did the kernel
            return 1
        status = json.loads(data).get("exit")
        if status is not None:
            return int(status)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
