"""A Jupyter server started by a test (``make lab`` or the zip's ``install.py`` command) on a free
loopback port with a random token and private config, runtime and settings folders; and the
links of a notebook's Markdown cells, followed through that server as a browser would."""
from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import signal
import socket
import subprocess
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Iterator, Optional

import pytest

TIMEOUT = 90
_MD_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
_HTML_LINK = re.compile(r"""href=["']([^"']+)["']""")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def server_args(port: Optional[int], token: str, work: Path) -> list:
    """What makes a server private to the test: its port (None: given otherwise), token and settings folders."""
    return ["--no-browser"] + ([f"--port={port}"] if port else []) + ["--port-retries=0", f"--IdentityProvider.token={token}",
            "--LabApp.expose_app_in_browser=True", "--LabApp.news_url=",
            f"--LabApp.user_settings_dir={work / 'settings'}", f"--LabApp.workspaces_dir={work / 'workspaces'}"]


def private_env(work: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("IRL_LAB_", "JUPYTER", "MAKE"))}
    env.update(JUPYTER_CONFIG_DIR=str(work / "config"), JUPYTER_RUNTIME_DIR=str(work / "runtime"), MPLBACKEND="Agg")
    return env


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args, **kwargs):  # a redirect (to the login page) is the answer itself
        return None


_OPENER = urllib.request.build_opener(_NoRedirect)


class Server:
    def __init__(self, base: str, token: str, proc: subprocess.Popen, started_in: float):
        self.base, self.token, self.proc, self.started_in = base, token, proc, started_in

    def request(self, path: str, method: str = "GET", body: Optional[bytes] = None,
                token: Optional[str] = "") -> tuple:
        """``(status, bytes)`` of ``path`` (server-absolute), authenticated by the token header."""
        headers = {"Authorization": f"token {self.token if token == '' else token}"} if token is not None else {}
        if body is not None:
            headers["Content-Type"] = "application/json"
        req = urllib.request.Request(self.base + path, data=body, method=method, headers=headers)
        try:
            with _OPENER.open(req, timeout=30) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.read()
        except OSError:  # not listening (yet)
            return 0, b""

    def json(self, path: str, method: str = "GET", obj=None):
        status, data = self.request(path, method, None if obj is None else json.dumps(obj).encode())
        assert status in (200, 201), f"{method} {path}: {status} {data[:300]!r}"
        return json.loads(data)


@contextlib.contextmanager
def serve(argv: list, cwd: Path, work: Path, port: int, token: str) -> Iterator[Server]:
    """Run ``argv`` (which must start a server on ``port`` with ``token``) until the block ends;
    then stop it and everything it started (its own process group), nothing else."""
    t0 = time.monotonic()
    proc = subprocess.Popen(argv, cwd=cwd, env=private_env(work), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, start_new_session=True)
    server = Server(f"http://127.0.0.1:{port}", token, proc, 0.0)
    try:
        while True:
            if server.request("/api/status")[0] == 200:
                break
            if proc.poll() is not None or time.monotonic() - t0 > TIMEOUT:
                out = proc.stdout.read().decode(errors="replace") if proc.poll() is not None else ""
                pytest.fail(f"{' '.join(map(str, argv[:3]))}: no Jupyter server within {TIMEOUT} s: {out[-3000:]}")
            time.sleep(0.2)
        server.started_in = time.monotonic() - t0
        yield server
    finally:
        with contextlib.suppress(ProcessLookupError):  # already gone (it failed to start)
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def new_token() -> str:
    return secrets.token_hex(16)


def markdown_links(nb_text: str) -> list:
    """Every link target of the notebook's Markdown cells (Markdown and HTML syntax)."""
    nb = json.loads(nb_text)
    links = []
    for c in nb["cells"]:
        if c["cell_type"] == "markdown":
            src = "".join(c["source"])
            links += _MD_LINK.findall(src) + _HTML_LINK.findall(src)
    return links


def follow(server: Server, href: str) -> str:
    """Follow a notebook link as JupyterLab does: a server-absolute path (``/irl-lab-book/...``)
    opens on the notebook's server. Returns the problem, or "" when the page (and its #anchor)
    is there."""
    url = urllib.parse.urlsplit(href)
    if url.scheme or url.netloc or not url.path.startswith("/"):
        return f"{href}: not a link to the course's server"
    status, body = server.request(url.path + (f"?{url.query}" if url.query else ""))
    if status != 200:
        return f"{href}: HTTP {status}"
    if url.fragment and f'id="{url.fragment}"' not in body.decode("utf-8", "replace"):
        return f"{href}: the page has no #{url.fragment}"
    return ""
