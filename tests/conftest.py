"""The test process renders with RenderEngineVtk only: a scenario's
``renderer: gl`` run in-process keeps VTK (the environment takes precedence
over the file). RenderEngineGl is tested in child processes
(tests/test_render_engine.py), since the two cannot share a process."""

import os

from closerange.systems.perception.render_engine import RENDERER_ENV

os.environ[RENDERER_ENV] = "vtk"
