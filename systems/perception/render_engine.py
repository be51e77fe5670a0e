"""Which render engine the simulated sensors use: Drake's RenderEngineVtk
(the default) or RenderEngineGl, one kind per process.

RenderEngineGl renders through GLX and needs an X display; RenderEngineVtk
renders headless through EGL. The two cannot share a process: once one has
made its OpenGL context current, the other's fails (measured with Drake
1.58 under Xvfb: VTK first, then GL, aborts the process with an X
``BadAccess`` on ``glXMakeCurrent``; GL first, then VTK, logs
``Unable to eglMakeCurrent`` for every VTK render). So the kind is a
property of the process, chosen before the first renderer is made, through
the environment variable ``CLOSERANGE_RENDERER`` (``vtk`` or ``gl``), which
every renderer closerange adds (cameras, laser scanners, the self-filters'
robot-only scenes) reads.

:func:`use_render_engine` is how a process asks for GL before its first
render (``closerange run`` with the scenario's ``renderer:``, a benchmark's
child process): it finds a display or starts ``Xvfb`` on a free one, sets
the variable, and falls back to VTK with a one-line note on stderr where GL
cannot start, or where this process has rendered with VTK already. Without
a GPU, GL renders in Mesa's llvmpipe like VTK does, in this process (Xvfb
itself stays idle); ``analysis/bench_perception.py`` and
``analysis/bench_realtime.py`` measure both.
"""

import os
import select
import shutil
import subprocess
import sys

from pydrake.geometry import (
    MakeRenderEngineGl,
    MakeRenderEngineVtk,
    RenderEngineGlParams,
    RenderEngineVtkParams,
)

from closerange.systems.common.config import ConfigError

RENDERER_ENV = "CLOSERANGE_RENDERER"
DEFAULT_RENDERER_NAME = "closerange_renderer"
RENDER_ENGINES = ("vtk", "gl")
XVFB_START_TIMEOUT = 10.0  # [s] for Xvfb to accept connections

# The kind of the first engine this process made (None: none yet). A
# module global on purpose: it stands for the OpenGL context, which is
# process-wide, and beside which an engine of the other kind crashes.
_made = {"kind": None}


def render_engine_kind():
    """The process's render engine, ``"vtk"`` (the default) or ``"gl"``,
    from ``CLOSERANGE_RENDERER``; another value raises ConfigError naming
    the variable and the value."""
    kind = os.environ.get(RENDERER_ENV, "vtk") or "vtk"
    if kind not in RENDER_ENGINES:
        raise ConfigError(
            f"{RENDERER_ENV} = {kind!r}: must be one of {RENDER_ENGINES}"
        )
    return kind


def make_render_engine(kind=None):
    """A new render engine of ``kind`` (default: the process's). GL without
    a usable X display raises ConfigError saying so."""
    kind = kind or render_engine_kind()
    if _made["kind"] not in (None, kind):
        raise ConfigError(
            f"renderer {kind}: this process renders with {_made['kind']} "
            "already (one render engine kind per process)"
        )
    if kind == "vtk":
        engine = MakeRenderEngineVtk(RenderEngineVtkParams())
    else:
        try:
            engine = MakeRenderEngineGl(RenderEngineGlParams())
        except RuntimeError as e:
            raise ConfigError(
                f"{RENDERER_ENV} = 'gl': RenderEngineGl cannot start "
                f"(DISPLAY = {os.environ.get('DISPLAY', '')!r}): {e}"
            ) from e
    _made["kind"] = kind
    return engine


def ensure_renderer(scene_graph, renderer_name=DEFAULT_RENDERER_NAME):
    """Adds the process's render engine to ``scene_graph`` under
    ``renderer_name`` unless one of that name is present."""
    if not scene_graph.HasRenderer(renderer_name):
        scene_graph.AddRenderer(renderer_name, make_render_engine())


def start_xvfb(xvfb="Xvfb"):
    """Starts ``Xvfb`` on a free display for this process and sets
    ``DISPLAY`` (children inherit it). Returns the display name, or None
    if Xvfb is not installed or does not start.

    The server stops about a second after this process exits, by a shell
    that watches the process: stopping it from an ``atexit`` hook would
    close the display under the GL context still open, and Xlib then
    ends the process with a fatal I/O error."""
    path = shutil.which(xvfb)
    if path is None:
        return None
    read_fd, write_fd = os.pipe()
    # The shell closes its copy of the pipe, so that an Xvfb that dies
    # before writing its display number ends the read below.
    watcher = (
        f'"$0" -displayfd {write_fd} -nolisten tcp -screen 0 64x64x24 '
        f"& server=$!; exec {write_fd}>&-; "
        f"while kill -0 {os.getpid()} 2>/dev/null; do "
        'sleep 1; done; kill "$server"; wait "$server"'
    )
    try:
        subprocess.Popen(
            ["/bin/sh", "-c", watcher, path],
            pass_fds=(write_fd,),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
    except OSError:
        os.close(read_fd)
        os.close(write_fd)
        return None
    os.close(write_fd)
    # Xvfb writes the display number once it accepts connections (EOF
    # and no number: it did not start).
    with os.fdopen(read_fd) as pipe:
        ready, _, _ = select.select([pipe], [], [], XVFB_START_TIMEOUT)
        number = pipe.readline().strip() if ready else ""
    if not number.isdigit():
        return None
    display = f":{number}"
    os.environ["DISPLAY"] = display
    return display


def use_render_engine(kind):
    """Chooses this process's render engine: ``"vtk"``, or ``"gl"`` on the
    X display in ``DISPLAY`` or, without one, on an Xvfb started here.
    Where GL cannot start, or this process has made an engine of the other
    kind already, prints a one-line note and keeps what works. Sets
    ``CLOSERANGE_RENDERER``; returns the kind in use."""
    if kind not in RENDER_ENGINES:
        raise ConfigError(f"renderer = {kind!r}: must be one of vtk, gl")
    reason = None
    if _made["kind"] not in (None, kind):
        reason = f"this process renders with {_made['kind']} already"
    elif kind == "gl" and _made["kind"] is None:
        if not os.environ.get("DISPLAY") and start_xvfb() is None:
            reason = "no X display and no Xvfb to start"
        else:
            try:
                make_render_engine("gl")
            except ConfigError as e:
                reason = str(e)
    if reason is not None:
        kept = _made["kind"] or "vtk"
        print(
            f"note: renderer {kind} unavailable ({reason}); "
            f"rendering with {kept}",
            file=sys.stderr,
        )
        kind = kept
    os.environ[RENDERER_ENV] = kind
    return kind


def use_scenario_render_engine(kind):
    """:func:`use_render_engine` with a scenario's ``renderer:``, unless
    ``CLOSERANGE_RENDERER`` is set: the environment (the user's choice, or
    the one this process made already) takes precedence over the file."""
    return use_render_engine(os.environ.get(RENDERER_ENV) or kind)
