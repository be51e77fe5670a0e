"""The render engine choice (systems/perception/render_engine.py): bad
values, the fallback to VTK, and RenderEngineGl's depth against
RenderEngineVtk's on a known scene. GL renders in a child process (the two
engines cannot share one; this pytest process renders with VTK only)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from closerange.systems.common.config import ConfigError
from closerange.systems.perception.render_engine import (
    RENDERER_ENV,
    render_engine_kind,
    use_render_engine,
)
from tests.fixtures.render_engine_scene import render_known_scene

REPO = Path(__file__).resolve().parents[1]


def test_a_bad_renderer_is_refused_naming_the_variable(monkeypatch):
    monkeypatch.setenv(RENDERER_ENV, "opengl")
    with pytest.raises(ConfigError, match="CLOSERANGE_RENDERER = 'opengl'"):
        render_engine_kind()
    with pytest.raises(ConfigError, match="renderer = 'metal'"):
        use_render_engine("metal")


def test_gl_without_a_display_falls_back_to_vtk_with_a_note(
    monkeypatch, capsys
):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setenv("PATH", "")  # no Xvfb to start
    monkeypatch.setenv(RENDERER_ENV, "vtk")
    assert use_render_engine("gl") == "vtk"
    assert os.environ[RENDERER_ENV] == "vtk"
    note = capsys.readouterr().err.strip().splitlines()
    assert len(note) == 1 and "renderer gl unavailable" in note[0]


def silhouettes(*depths):
    """Pixels within one pixel of a depth edge (a jump > 5 cm to a
    neighbour, or valid next to invalid) in any of ``depths``."""
    edge = np.zeros(depths[0].shape, bool)
    for z in depths:
        z = np.where(np.isfinite(z) & (z > 0), z, 100.0)
        jump = np.zeros_like(edge)
        jump[:, 1:] |= np.abs(np.diff(z, axis=1)) > 0.05
        jump[:, :-1] |= np.abs(np.diff(z, axis=1)) > 0.05
        jump[1:] |= np.abs(np.diff(z, axis=0)) > 0.05
        jump[:-1] |= np.abs(np.diff(z, axis=0)) > 0.05
        edge |= jump
    return ndimage.binary_dilation(edge)


@pytest.mark.skipif(
    not os.environ.get("DISPLAY") and shutil.which("Xvfb") is None,
    reason="RenderEngineGl needs an X display: no DISPLAY and no Xvfb",
)
def test_gl_depth_agrees_with_vtk_on_a_known_scene(tmp_path):
    out = tmp_path / "gl.npz"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "tests.fixtures.render_engine_scene",
            "gl",
            str(out),
        ],
        cwd=REPO,
        check=True,
        timeout=120,
        env=dict(os.environ, NUMBA_NUM_THREADS="1"),
    )
    gl = np.load(out)
    assert str(gl["kind"]) == "gl"  # GL ran: Xvfb started and GL works
    gl_depth = gl["depth"]
    vtk_depth, expected = render_known_scene()  # this process: VTK
    edges = silhouettes(gl_depth, vtk_depth)
    assert 0.005 < edges.mean() < 0.2  # the box's outline, not the image
    valid_gl = np.isfinite(gl_depth) & (gl_depth > 0)
    valid_vtk = np.isfinite(vtk_depth) & (vtk_depth > 0)
    # Same valid mask except at silhouette edges (rasterisation rules).
    assert not np.any((valid_gl != valid_vtk) & ~edges)
    both = valid_gl & valid_vtk & ~edges
    assert both.mean() > 0.8
    # Per pixel: both are float32 renders of the same triangles, ≈ 1e-6 m
    # apart (the same half-pixel principal point; half a pixel's error on
    # this tilted wall would be 2-4 mm); 0.1 mm bounds that.
    np.testing.assert_allclose(gl_depth[both], vtk_depth[both], atol=1e-4)
    # Where the wall is seen, both are its analytic depth.
    wall = both & (np.abs(vtk_depth - expected) < 0.05)
    assert wall.mean() > 0.5
    np.testing.assert_allclose(gl_depth[wall], expected[wall], atol=1e-4)


def test_a_bad_scenario_renderer_names_the_field(tmp_path):
    from closerange.diagrams.scenario import SCENARIO_DIR, load_scenario

    path = tmp_path / "bad.yaml"
    path.write_text(
        f"base: {SCENARIO_DIR / 'close_range_monitor.yaml'}\n"
        "renderer: opengl\n"
    )
    with pytest.raises(ConfigError, match="renderer = 'opengl'"):
        load_scenario(path)


def test_a_process_that_rendered_with_vtk_keeps_it(monkeypatch, capsys):
    """GL beside VTK's context would crash the process: asking for GL
    after a VTK engine exists keeps VTK with a note, and making one
    directly is a ConfigError (no GL context is created either way)."""
    from closerange.systems.perception.render_engine import (
        make_render_engine,
    )

    monkeypatch.setenv(RENDERER_ENV, "vtk")
    make_render_engine("vtk")
    assert use_render_engine("gl") == "vtk"
    assert "renders with vtk already" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="renders with vtk already"):
        make_render_engine("gl")


def test_an_x_server_that_dies_at_start_gives_no_display(monkeypatch):
    """``false`` in Xvfb's place exits before writing a display number:
    start_xvfb returns None at once (no hang) and leaves DISPLAY alone."""
    from closerange.systems.perception.render_engine import start_xvfb

    monkeypatch.delenv("DISPLAY", raising=False)
    assert start_xvfb("false") is None
    assert "DISPLAY" not in os.environ
