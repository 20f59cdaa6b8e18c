"""Check a recording in a real browser: rerun's web viewer in headless Chromium.

Serves recordings over HTTP (with CORS) beside rerun's web viewer (``rerun --serve-web``),
opens each in headless Chromium (software WebGL through SwiftShader), waits ``--wait``
seconds, takes a screenshot, and fails if the DevTools console reported an error or an
uncaught exception (the failed font fetches of a machine without internet excepted).

Each ``--when timeline@value`` (``attempt@1``, ``sim_time@20.5s``) is a moment to show. The
web viewer has no URL or blueprint setting that moves its time cursor for a recording file
(``#when=`` is for a recording on a Rerun server, and the blueprint's time panel has no cursor
field). So for each moment the recording is cut there: a copy holding the static data and
every row up to that time on that timeline, with the project's blueprint opened on that
timeline in the "following" play state, which puts the cursor at the end of the data
(``recording_<name>.rrd`` beside the screenshots, removed afterwards unless ``--keep-cuts``).
Without ``--when`` the whole recording is shown. Slow (the page takes 60-120 s to load on 2
busy cores): not part of the test suite.

Run: ``python experiments/check_recording_browser.py --rrd runs/x/recordings/episode_0000.rrd
--when attempt@1 --when sim_time@20s --name attempt --name lift --out docs/images``
(needs ``apt-get install chromium``)
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import functools
import http.server
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
import uuid
from pathlib import Path
from urllib.parse import quote, urlsplit

CHROMIUM_FLAGS = [
    "--headless=new",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--enable-webgl",
    "--no-sandbox",
    "--disable-background-networking",
    "--no-first-run",
    "--window-size=1600,1000",
]


#: Messages of a machine without internet (the viewer's optional remote fetches), not viewer errors.
OFFLINE_NOISE = ("ERR_NAME_NOT_RESOLVED", "ERR_INTERNET_DISCONNECTED")


class CorsHandler(http.server.SimpleHTTPRequestHandler):
    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args) -> None:  # quiet
        pass


def serve_folder(folder: Path, port: int) -> http.server.ThreadingHTTPServer:
    handler = functools.partial(CorsHandler, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", port), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def wait_http(url: str, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while True:
        try:
            urllib.request.urlopen(url, timeout=2).read(1)
            return
        except OSError:
            if time.monotonic() > end:
                raise RuntimeError(f"{url} did not answer within {timeout_s:.0f} s") from None
            time.sleep(0.5)


def is_local(url: str) -> bool:
    """Whether a request goes to this machine (the viewer, the served files) or is inline."""
    host = urlsplit(url).hostname
    return host in (None, "127.0.0.1", "localhost") or url.startswith(("data:", "blob:"))


async def capture(debug_port: int, url: str, wait_s: float, png: Path) -> list[str]:
    """Load ``url`` in the first page target, wait, screenshot to ``png``; the error messages.

    A machine without internet fails the viewer's requests to other hosts (web fonts); those,
    and the ``Failed to fetch`` console errors they cause, are printed, not counted, as long
    as every failed request went to another host."""
    from websockets.asyncio.client import connect

    targets = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{debug_port}/json").read())
    ws_url = next(t["webSocketDebuggerUrl"] for t in targets if t["type"] == "page")
    errors: list[str] = []
    fetch_errors: list[str] = []
    urls: dict[str, str] = {}
    failed: list[tuple[str, str]] = []  # (url, error text)
    async with connect(ws_url, max_size=2**28) as ws:
        ids = iter(range(1, 10**6))
        pending: dict[int, asyncio.Future] = {}

        async def reader() -> None:
            async for raw in ws:
                msg = json.loads(raw)
                if "id" in msg and msg["id"] in pending:
                    pending.pop(msg["id"]).set_result(msg)
                method, params = msg.get("method"), msg.get("params", {})
                if method == "Network.requestWillBeSent":
                    urls[params["requestId"]] = params["request"]["url"]
                elif method == "Network.loadingFailed":
                    failed.append((urls.get(params["requestId"], "?"), params.get("errorText", "")))
                text = json.dumps(params)
                if any(noise in text for noise in OFFLINE_NOISE):
                    continue
                if method == "Runtime.exceptionThrown":
                    errors.append("exception: " + json.dumps(params.get("exceptionDetails", {}))[:300])
                elif method == "Runtime.consoleAPICalled" and params.get("type") == "error":
                    (fetch_errors if "Failed to fetch" in text else errors).append(
                        "console: "
                        + " ".join(str(a.get("value", a.get("description", ""))) for a in params["args"])[
                            :300
                        ]
                    )
                elif method == "Log.entryAdded" and params["entry"].get("level") == "error":
                    errors.append("log: " + params["entry"].get("text", "")[:300])

        async def call(method: str, **params) -> dict:
            i = next(ids)
            pending[i] = asyncio.get_running_loop().create_future()
            await ws.send(json.dumps({"id": i, "method": method, "params": params}))
            return await pending[i]

        task = asyncio.create_task(reader())
        for domain in ("Runtime", "Log", "Page", "Network"):
            await call(f"{domain}.enable")
        await call("Page.navigate", url=url)
        await asyncio.sleep(wait_s)
        shot = await call("Page.captureScreenshot", format="png")
        png.write_bytes(base64.b64decode(shot["result"]["data"]))
        task.cancel()
    for failed_url, reason in failed:
        print(f"   failed request: {failed_url} ({reason})")
    if any(is_local(u) for u, _ in failed):
        errors += [f"failed request: {u} ({r})" for u, r in failed if is_local(u)] + fetch_errors
    elif fetch_errors:
        print(f"   {len(fetch_errors)} 'Failed to fetch' console errors, all from requests to other hosts")
    return errors


def parse_when(when: str) -> tuple[str, int]:
    """``attempt@3`` -> ("attempt", 3); ``sim_time@12.5s`` -> ("sim_time", 12_500_000_000 ns)."""
    timeline, sep, value = when.partition("@")
    if not sep or not timeline or not value:
        raise SystemExit(f"--when {when!r}: expected timeline@value, e.g. attempt@1 or sim_time@12.5s")
    try:
        if value.endswith("s"):
            return timeline, round(float(value[:-1]) * 1e9)
        return timeline, int(value)
    except ValueError:
        raise SystemExit(f"--when {when!r}: {value!r} is not an integer or seconds (12.5s)") from None


def cut_recording(src: Path, when: str, dst: Path) -> Path:
    """A copy of ``src`` holding its static data and every row at or before ``when`` on that
    timeline (chunks without that timeline are kept whole), opened on that timeline."""
    import pyarrow.compute as pc
    import rerun as rr
    from rerun.chunk import Chunk, RrdReader

    from hggd_sim.viz.stream import default_blueprint

    timeline, value = parse_when(when)
    reader = RrdReader(src)
    app_id = reader.recordings()[0].application_id
    chunks = []
    for chunk in reader.store().stream():
        if chunk.is_static or timeline not in chunk.timeline_names:
            chunks.append(chunk)
            continue
        batch = chunk.to_record_batch()
        keep = pc.less_equal(batch.column(timeline).cast("int64"), value)
        kept = batch.filter(pc.fill_null(keep, False))
        if kept.num_rows:
            chunks.extend(Chunk.from_record_batch(kept, entity_path=chunk.entity_path))
    rec = rr.RecordingStream(app_id, recording_id=f"cut-{uuid.uuid4().hex[:8]}")
    rec.save(dst, default_blueprint=default_blueprint(timeline, play_state="following"))
    rec.send_chunks(chunks)
    rec.flush()
    rec.disconnect()
    return dst


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rrd", type=Path, required=True)
    parser.add_argument("--when", action="append", default=[], help="timeline@value, e.g. attempt@1")
    parser.add_argument("--name", action="append", default=[], help="screenshot name per --when")
    parser.add_argument("--keep-cuts", action="store_true", help="keep the cut recordings")
    parser.add_argument("--out", type=Path, default=Path("docs/images"))
    parser.add_argument("--wait", type=float, default=90.0, help="seconds to let each page load")
    parser.add_argument("--web-port", type=int, default=9090)
    parser.add_argument("--http-port", type=int, default=8765)
    parser.add_argument("--debug-port", type=int, default=9222)
    args = parser.parse_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        sys.exit("chromium not found (apt-get install -y chromium)")
    if args.name and len(args.name) != len(args.when):
        sys.exit(f"{len(args.name)} --name for {len(args.when)} --when")
    for port in (args.web_port, args.http_port, args.debug_port):
        with socket.socket() as probe:
            if probe.connect_ex(("127.0.0.1", port)) == 0:
                sys.exit(f"port {port} is in use (an earlier viewer still running?): pick another")
    rrd = args.rrd.resolve()
    args.out.mkdir(parents=True, exist_ok=True)
    names = args.name or [w.replace("@", "_").replace(".", "_") for w in args.when] or ["default"]
    shows: list[tuple[str, Path]] = []  # (name, the file to load), all in the served folder
    cuts_dir = Path(tempfile.mkdtemp(prefix="rrd_cuts_"))
    if not args.when:
        shutil.copy(rrd, cuts_dir / rrd.name)
        shows.append((names[0], cuts_dir / rrd.name))
    for when, name in zip(args.when, names, strict=True):
        cut = cut_recording(rrd, when, cuts_dir / f"recording_{name}.rrd")
        print(f"{when}: cut to {cut} ({cut.stat().st_size / 2**20:.1f} MiB)")
        shows.append((name, cut))
    http_server = serve_folder(cuts_dir, args.http_port)
    viewer = subprocess.Popen(
        [sys.executable, "-m", "rerun", "--serve-web", "--web-viewer-port", str(args.web_port)]
        + ["--bind", "127.0.0.1"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # `python -m rerun` starts the viewer binary as a child
    )
    profile = tempfile.mkdtemp(prefix="chromium_")
    browser = subprocess.Popen(
        [
            chromium,
            *CHROMIUM_FLAGS,
            f"--remote-debugging-port={args.debug_port}",
            f"--user-data-dir={profile}",
        ]
        + ["about:blank"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    failed = False
    try:
        wait_http(f"http://127.0.0.1:{args.web_port}/", 60)
        wait_http(f"http://127.0.0.1:{args.debug_port}/json/version", 60)
        for name, path in shows:
            data = f"http://127.0.0.1:{args.http_port}/{quote(path.name)}"
            url = f"http://127.0.0.1:{args.web_port}/?url={quote(data, safe='')}"
            png = args.out / f"recording_{name}.png"
            t = time.perf_counter()
            errors = asyncio.run(capture(args.debug_port, url, args.wait, png))
            print(f"{name}: {png} after {time.perf_counter() - t:.0f} s, {len(errors)} errors")
            for e in errors:
                print("  ", e)
            failed |= bool(errors)
    finally:
        browser.terminate()
        os.killpg(viewer.pid, signal.SIGTERM)  # the wrapper and the viewer binary
        http_server.shutdown()
        shutil.rmtree(profile, ignore_errors=True)
        if args.keep_cuts:
            print(f"cut recordings kept in {cuts_dir}")
        else:
            shutil.rmtree(cuts_dir, ignore_errors=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
