"""Screenshots of Meshcat replays with headless Chromium (Debian's chromium).

  python -m closerange.analysis.screenshot out/walkby_demo/replay.html
  docs/images/walkby_demo.png

``replay_figure`` is the evidence producer of the replay pictures in docs/
and the README: it runs a scenario and screenshots its replay.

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
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    # Without it Chromium 156 hung on a replay (no file, never exiting) in
    # 8 of 45 runs here; with it, in 0 of 60.
    "--run-all-compositor-stages-before-draw",
]


def chromium_path():
    """Path of a Chromium binary, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot_html(
    html_path,
    png_path,
    width=1024,
    height=768,
    wait_ms=10000,
    timeout_s=None,
    attempts=2,
):
    """Opens ``html_path`` in headless Chromium and saves a PNG screenshot.

    ``wait_ms`` of virtual time lets the page load and play its animation.
    Chromium's ``--timeout`` (real time) bounds pages whose virtual time
    never settles (replays with many animated objects would otherwise hang).
    A Chromium still running after ``timeout_s`` (default: its ``--timeout``
    plus 30 s) is killed and, up to ``attempts`` times in all, started again.
    Raises RuntimeError if Chromium is missing or writes no file; the error
    quotes Chromium's last messages.
    """
    browser = chromium_path()
    if browser is None:
        raise RuntimeError("no chromium on PATH (apt-get install chromium)")
    html_path = Path(html_path).resolve()
    png_path = Path(png_path).resolve()
    png_path.parent.mkdir(parents=True, exist_ok=True)
    png_path.unlink(missing_ok=True)  # An old file must not pass as new.
    if timeout_s is None:
        timeout_s = (wait_ms + 15000) / 1000 + 30
    failures = []
    for _ in range(attempts):
        failure = _screenshot_once(
            browser, html_path, png_path, width, height, wait_ms, timeout_s
        )
        if failure is None:
            return png_path
        failures.append(failure)
    raise RuntimeError(
        f"chromium wrote no screenshot for {html_path} in {attempts} "
        "attempts:\n" + "\n".join(failures)
    )


def _screenshot_once(
    browser, html_path, png_path, width, height, wait_ms, timeout_s
):
    """One Chromium run; None on success, else what went wrong."""
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
        command = [
            browser,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={profile}",
            f"--window-size={width},{height}",
            f"--virtual-time-budget={wait_ms}",
            f"--timeout={wait_ms + 15000}",
            f"--screenshot={png_path}",
            html_path.as_uri(),
        ]
        log_path = Path(profile) / "chromium.log"
        with open(log_path, "w") as log:
            process = subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
            try:
                process.wait(timeout=timeout_s)
                outcome = f"exit code {process.returncode}"
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
                outcome = f"killed after {timeout_s} s"
        if png_path.exists():
            return None
        return f"{outcome}; its last messages:\n{_log_tail(log_path)}"


def _log_tail(log_path, lines=15):
    """Chromium's last messages, without its harmless D-Bus complaints."""
    text = log_path.read_text(errors="replace").splitlines()
    return "\n".join([line for line in text if "dbus" not in line][-lines:])


def replay_figure(
    context,
    scenario,
    image,
    alt,
    duration=None,
    width=1024,
    height=768,
    wait_ms=10000,
):
    """Runs ``scenario`` with Meshcat (its YAML's camera pose), screenshots
    the replay into docs/images/``image`` and returns the picture's
    Markdown."""
    from closerange.diagrams.runner import make_meshcat, run_scenario

    result = run_scenario(
        scenario,
        context.out_dir / scenario,
        duration=duration,
        meshcat=make_meshcat(),
        progress=False,
        plots=False,
    )
    screenshot_html(
        result.out_dir / "replay.html",
        context.images / image,
        width,
        height,
        wait_ms,
    )
    return context.image_link(image, alt)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("html")
    parser.add_argument("png")
    parser.add_argument("--width", type=int, default=1024)
    parser.add_argument("--height", type=int, default=768)
    parser.add_argument("--wait-ms", type=int, default=10000)
    args = parser.parse_args(argv)
    print(
        screenshot_html(
            args.html, args.png, args.width, args.height, args.wait_ms
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
