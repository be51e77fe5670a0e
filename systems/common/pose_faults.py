"""Recognising a non-finite pose reported by Drake's SceneGraph.

SceneGraph refuses NaN/inf on a pose input port with a RuntimeError when a
QueryObject is first read. Systems that read the query turn exactly that
error into their documented fault (a conservative output plus a ``fault``
flag); every other error still propagates."""

_SCENE_GRAPH_NON_FINITE_POSE = "non-finite value"


def is_non_finite_pose_error(error):
    """True iff ``error`` (a RuntimeError from a QueryObject) is
    SceneGraph's report of a NaN/inf pose input."""
    return isinstance(error, RuntimeError) and (
        _SCENE_GRAPH_NON_FINITE_POSE in str(error)
    )
