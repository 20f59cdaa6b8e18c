"""Opening a recording: native where there is a display, else rerun's web viewer."""

from __future__ import annotations

from pathlib import Path
from urllib.parse import parse_qs, urlparse

import pytest

from hggd_sim.errors import HggdSimError
from hggd_sim.viz import viewer


@pytest.mark.parametrize(
    ("env", "platform", "expected"),
    [
        ({}, "linux", False),
        ({"DISPLAY": ""}, "linux", False),
        ({"DISPLAY": ":0"}, "linux", True),
        ({"WAYLAND_DISPLAY": "wayland-0"}, "linux", True),
        ({}, "darwin", True),
        ({}, "win32", True),
    ],
)
def test_display_detection(env, platform, expected):
    assert viewer.has_display(env, platform) is expected


def test_web_viewer_command_url_and_port_forward():
    server = viewer.WebViewer(Path("runs/x/episode_0003.rrd"), web_port=9191, grpc_port=9877)
    cmd = server.command()
    assert cmd[1:4] == ["-m", "rerun", "--serve-web"]
    assert cmd[cmd.index("--web-viewer-port") + 1] == "9191"
    assert cmd[cmd.index("--port") + 1] == "9877"
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1"
    assert cmd[-1] == "runs/x/episode_0003.rrd"
    url = urlparse(server.url())
    assert (url.hostname, url.port) == ("127.0.0.1", 9191)
    assert parse_qs(url.query)["url"] == ["rerun+http://127.0.0.1:9877/proxy"]
    text = server.instructions(host="gpu-box")
    assert "ssh -L 9191:127.0.0.1:9191 -L 9877:127.0.0.1:9877 gpu-box" in text
    assert server.url() in text and "episode_0003.rrd" in text


def test_view_serves_the_web_viewer_without_a_display(tmp_path, monkeypatch, capsys):
    path = tmp_path / "e.rrd"
    path.write_bytes(b"x")
    calls = []
    monkeypatch.setattr(viewer.subprocess, "call", lambda cmd: calls.append(cmd) or 0)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(viewer.sys, "platform", "linux")
    assert viewer.view(path) == 0
    assert "--serve-web" in calls[-1] and "ssh -L" in capsys.readouterr().out
    monkeypatch.setenv("DISPLAY", ":0")
    viewer.view(path)
    assert "--serve-web" not in calls[-1] and calls[-1][-1] == str(path)
    viewer.view(path, web=True)
    assert "--serve-web" in calls[-1]


def test_missing_recording_is_named(tmp_path):
    with pytest.raises(HggdSimError, match="nope.rrd: no such recording"):
        viewer.view(tmp_path / "nope.rrd")
