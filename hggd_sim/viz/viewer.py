"""Opening a recording: the native rerun viewer where there is a display, else the web viewer.

Without a display (no ``DISPLAY`` or ``WAYLAND_DISPLAY`` on Linux, e.g. over SSH) the native
viewer cannot open a window, so the recording is served with rerun's web viewer instead,
bound to 127.0.0.1, and the URL to open and the ``ssh -L`` line that forwards both ports to
a laptop are printed.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from hggd_sim.errors import HggdSimError

#: Ports of the web viewer (the page) and of rerun's gRPC server (the data).
WEB_VIEWER_PORT = 9090
GRPC_PORT = 9876


def has_display(environ: Mapping[str, str] | None = None, platform: str | None = None) -> bool:
    """Whether a native window can open: always on macOS and Windows, else if DISPLAY or
    WAYLAND_DISPLAY is set."""
    env = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform == "darwin" or platform.startswith("win"):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


@dataclass(frozen=True)
class WebViewer:
    """How one recording is served to a browser."""

    path: Path
    web_port: int = WEB_VIEWER_PORT
    grpc_port: int = GRPC_PORT
    bind: str = "127.0.0.1"

    def command(self) -> list[str]:
        """The ``rerun --serve-web`` command line."""
        return [
            sys.executable,
            "-m",
            "rerun",
            "--serve-web",
            "--web-viewer-port",
            str(self.web_port),
            "--port",
            str(self.grpc_port),
            "--bind",
            self.bind,
            str(self.path),
        ]

    def url(self) -> str:
        """The page to open: the web viewer, pointed at the gRPC proxy."""
        proxy = f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"
        return f"http://127.0.0.1:{self.web_port}/?url={quote(proxy, safe='')}"

    def instructions(self, host: str | None = None) -> str:
        """What to print: the URL and the port-forward line for a laptop."""
        host = host or socket.gethostname()
        ports = f"-L {self.web_port}:127.0.0.1:{self.web_port} -L {self.grpc_port}:127.0.0.1:{self.grpc_port}"
        return "\n".join(
            [
                f"serving {self.path} with rerun's web viewer (no display here).",
                f"open: {self.url()}",
                f"from a laptop, forward the ports first: ssh {ports} {host}",
                f"or copy it and open it there: scp {host}:{self.path.resolve()} . && rerun {self.path.name}",
                "stop with Ctrl-C.",
            ]
        )


def view(
    path: str | os.PathLike[str],
    web: bool = False,
    web_port: int = WEB_VIEWER_PORT,
    grpc_port: int = GRPC_PORT,
) -> int:
    """Open ``path`` natively, or serve it on the web (``web`` or no display); the exit code."""
    path = Path(path)
    if not path.is_file():
        raise HggdSimError(f"{path}: no such recording")
    if not web and has_display():
        return subprocess.call([sys.executable, "-m", "rerun", str(path)])
    server = WebViewer(path, web_port, grpc_port)
    print(server.instructions(), flush=True)
    try:
        return subprocess.call(server.command())
    except KeyboardInterrupt:
        return 0
