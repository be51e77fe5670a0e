"""Screenshots of Meshcat replays with headless Chromium (Debian's chromium).

  python -m analysis.screenshot out/walkby_demo/replay.html docs/images/walkby.png

Chromium renders WebGL with SwiftShader (no GPU needed). The flags keep it off
the network: this machine has none, and background requests would only stall.
"""

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--hide-scrollbars",
]


def chromium_path():
    """Path of a Chromium binary, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot_html(html_path, png_path, width=1024, height=768,
                    wait_ms=10000, timeout_s=120):
    """Opens ``html_path`` in headless Chromium and saves a PNG screenshot.

    ``wait_ms`` of virtual time lets the page load and play its animation.
    Chromium's ``--timeout`` (real time) bounds pages whose virtual time
    never settles (replays with many animated objects would otherwise hang).
    Raises RuntimeError if Chromium is missing or writes no file."""
    browser = chromium_path()
    if browser is None:
        raise RuntimeError("no chromium on PATH (apt-get install chromium)")
    html_path = Path(html_path).resolve()
    png_path = Path(png_path).resolve()
    png_path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
        command = [browser, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                   f"--window-size={width},{height}",
                   f"--virtual-time-budget={wait_ms}",
                   f"--timeout={wait_ms + 15000}",
                   f"--screenshot={png_path}", html_path.as_uri()]
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL,
                                   start_new_session=True)
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    if not png_path.exists():
        raise RuntimeError(f"chromium wrote no screenshot for {html_path}")
    return png_path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("html")
    parser.add_argument("png")
    parser.add_argument("--width", type=int, default=1024)
    parser.add_argument("--height", type=int, default=768)
    parser.add_argument("--wait-ms", type=int, default=10000)
    args = parser.parse_args(argv)
    print(screenshot_html(args.html, args.png, args.width, args.height,
                          args.wait_ms))
    return 0


if __name__ == "__main__":
    sys.exit(main())
