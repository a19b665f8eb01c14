"""A live meshcat server that listens on 127.0.0.1 only (for :meth:`clickdiff_lite.viz.scene.Scene.send`).

``meshcat.Visualizer()`` starts ``python -m meshcat.servers.zmqserver``: its ZMQ socket binds 127.0.0.1, but its
web server (tornado, port 7000 and up) listens on every interface (``0.0.0.0`` and ``[::]``), so anyone on the
network could open the viewer and see the scene. :func:`local_visualizer` starts the same server (meshcat's own
``ZMQWebSocketBridge``) with its web server bound to 127.0.0.1 as well, and returns a ``meshcat.Visualizer``
connected to it::

    from clickdiff_lite.viz.meshcat_server import local_visualizer

    vis = local_visualizer()          # prints the viewer's URL, http://127.0.0.1:7000/static/
    scene.send(vis)
    vis.window.server_proc.kill()     # or leave it: it is stopped when Python exits

To look at it from another machine, forward the port over SSH (``ssh -L 7000:127.0.0.1:7000 host``) rather than
opening it to the network.

This file also runs on its own (``python clickdiff_lite/viz/meshcat_server.py``: it imports only meshcat, so the
server starts in a second), printing ``zmq_url=...`` and ``web_url=...`` like meshcat's server.
"""
from __future__ import annotations

import atexit
import os
import subprocess
import sys
import tempfile
import time

#: The only address the server's sockets (ZMQ and web) listen on.
HOST = "127.0.0.1"


def _bridge_class():
    import warnings

    with warnings.catch_warnings():  # meshcat's server module pulls in pyzmq's deprecated eventloop
        warnings.simplefilter("ignore", DeprecationWarning)
        from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LocalBridge(ZMQWebSocketBridge):
        """meshcat's ZMQ/websocket bridge with its tornado web server listening on ``self.host`` (127.0.0.1)
        instead of every interface (its ZMQ socket already binds ``tcp://<host>:<port>``)."""

        def make_app(self):
            app = super().make_app()
            listen, host = app.listen, self.host

            def listen_on_host(port, address=None, **kwargs):  # meshcat calls app.listen(port): no address
                return listen(port, address=host, **kwargs)

            app.listen = listen_on_host
            return app

    return LocalBridge


def main() -> None:
    """Run the server in this process (prints ``zmq_url=`` and ``web_url=`` lines, then serves until killed)."""
    bridge = _bridge_class()(host=HOST)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


def start_server(timeout: float = 60.0) -> tuple[subprocess.Popen, str, str]:
    """Start the local server as a subprocess; returns ``(process, zmq_url, web_url)``. The process is killed when
    this Python exits. Raises ``RuntimeError`` with the server's output when it does not start in ``timeout`` s."""
    log = tempfile.NamedTemporaryFile(prefix="clickdiff-meshcat-", suffix=".log", delete=False)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-u", os.path.abspath(__file__)], stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, env=env, start_new_session=True)
    log.close()
    atexit.register(_stop, proc, log.name)
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with open(log.name, encoding="utf-8", errors="replace") as f:
            text = f.read()
        for line in text.splitlines():
            key, _, value = line.strip().partition("=")
            if key in ("zmq_url", "web_url") and value:
                urls[key] = value
        if len(urls) == 2:
            return proc, urls["zmq_url"], urls["web_url"]
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    _stop(proc, log.name)
    raise RuntimeError(f"the local meshcat server did not start (exit code {proc.poll()}); its output:\n{text}")


def local_visualizer(timeout: float = 60.0):
    """A ``meshcat.Visualizer`` on a new local server (:func:`start_server`) that listens on 127.0.0.1 only;
    ``vis.window.server_proc`` is the server process."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import meshcat

    proc, zmq_url, _web_url = start_server(timeout)
    vis = meshcat.Visualizer(zmq_url=zmq_url)
    vis.window.server_proc = proc
    return vis


def _stop(proc: subprocess.Popen, log: str | None = None) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    if log:
        try:
            os.unlink(log)
        except OSError:
            pass


if __name__ == "__main__":
    main()
