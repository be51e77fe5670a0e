import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams

from closerange.systems.skin.proximity_skin import ProximitySkinConfig
from closerange.systems.skin.skin_meshcat import SkinMeshcatVisualizer
from tests.test_proximity_skin import make_scene, place_hand


def test_colours_and_drawing():
    config = ProximitySkinConfig(noise_std=0.0)
    diagram, plant, skin, context = make_scene(config)
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    visualizer = SkinMeshcatVisualizer(meshcat, skin, 0.5)
    roles = skin.element_roles
    voltages = np.full(49, 0.5)
    pressed = int(skin.force_indices[0])
    voltages[pressed] = 2.5  # 2 V above rest: full red
    detector = int(skin.detector_indices[0])
    voltages[detector] = 5.0  # saturated: cyan
    missing = int(skin.force_indices[1])
    voltages[missing] = np.nan
    rgb = visualizer.colours(voltages)
    assert tuple(rgb[:, pressed]) == (255, 0, 0)
    assert tuple(rgb[:, missing]) == (255, 0, 255)
    rest = int(skin.force_indices[2])
    assert tuple(rgb[:, rest]) == (255, 255, 255)
    assert rgb[1, detector] == 255 and rgb[2, detector] == 255
    emitter = int(np.nonzero(roles == 1)[0][0])
    assert tuple(rgb[:, emitter]) == (127, 127, 127)
    # Drawing a frame: the taxels land on the skin (the test scene's frames).
    place_hand(plant, context, [5.0, 5.0, 5.0])
    query = skin.GetInputPort("query_object").Eval(
        skin.GetMyContextFromRoot(context)
    )
    p_WT, _ = skin.taxel_poses_W(query)
    assert np.allclose(np.linalg.norm(p_WT[:, :2] - [0.3, -0.2], axis=1), 0.06)
    vis_context = visualizer.CreateDefaultContext()
    visualizer.GetInputPort("query_object").FixValue(vis_context, query)
    visualizer.GetInputPort("element_voltages").FixValue(vis_context, voltages)
    visualizer.ForcedPublish(vis_context)
    assert meshcat.HasPath("skin/taxels/frame_0")
