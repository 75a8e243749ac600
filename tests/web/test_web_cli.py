"""`mapof-gcs web` as a process: prints the token URL, serves it, stops on SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

from peers.signing import write_keypair
from peers.testing import free_tcp_port


def test_mapof_gcs_web_prints_a_token_url_and_stops_on_sigterm(tmp_path: Path) -> None:
    """The URL carries a fresh token; without it 403; a non-loopback host without TLS is exit 2."""
    write_keypair(tmp_path / "gcs.key", tmp_path / "gcs.pub")
    base = [sys.executable, "-m", "peers.gcs", "--fleet", "test",
            "--key", str(tmp_path / "gcs.key"), "--listen", f"tcp/127.0.0.1:{free_tcp_port()}"]
    refused = subprocess.run([*base, "web", "--host", "0.0.0.0", "--allow-remote"],
                             check=False, capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and "TLS is required" in refused.stderr, refused.stderr
    urls = []
    for _ in range(2):
        process = subprocess.Popen(
            [*base, "web", "--port", "0", "--origin", "47.3977", "8.5456", "500"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        try:
            assert process.stdout is not None
            line = process.stdout.readline()
            assert line.startswith("fleet map: http://127.0.0.1:"), line
            url = line.split()[-1]
            urls.append(url)
            with urllib.request.urlopen(url, timeout=10) as page:
                assert page.status == 200 and b"fleet map" in page.read()
            try:
                urllib.request.urlopen(url.split("?")[0], timeout=10)
                raise AssertionError("served without the token")
            except urllib.error.HTTPError as exc:
                assert exc.code == 403
            process.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + 20
            while process.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
            assert process.returncode is not None, "did not stop on SIGTERM"
        finally:
            if process.poll() is None:
                process.kill()
                process.wait(10)
    assert urls[0].split("token=")[1] != urls[1].split("token=")[1]  # a new token every run
