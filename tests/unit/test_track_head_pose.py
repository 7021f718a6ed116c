"""`track` on the real Face Cap session: its head motion replays within 1 degree of the capture."""

import numpy as np
import pytest

from runtime.parameters import HEAD_CHANNELS

pytestmark = pytest.mark.data


def _angle(a, b):
    return np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1)))


@pytest.fixture
def facecap(shared_data):
    from conformation.speaker.generic import load_generic
    from conformation.speaker.pipeline import build_session
    from conformation.speaker.sessions import load_session

    lee = shared_data / "leeperrysmith"
    session = load_session(shared_data / "facecap-session", generic=lee / "LeePerrySmith.glb",
                           landmarks=lee / "landmarks.json")
    generic = load_generic(session.generic_mesh, session.generic_landmarks, texture=lee / "Map-COL.jpg")
    return build_session(session, generic).package, shared_data / "facecap-session" / "markers.c3d"


def test_the_replayed_head_follows_the_captured_skull_markers(facecap):
    from conformation.speaker.mocap import read_mocap
    from conformation.speaker.sessions import rigid_fit
    from conformation.speaker.tracking import track_mocap
    from conformation.registration import place
    from runtime.pose import apply_pose, pose_matrix
    from runtime.tracks import head_pose_centre

    package, c3d = facecap
    mocap = read_mocap(c3d)
    track, _ = track_mocap(package, mocap, head_pose=True)
    assert track.parameters[-6:] == HEAD_CHANNELS
    skull = list(package.markers.skull)
    loc = np.array([package.fleshpoints[s] for s in skull], dtype=np.float64)
    index = [mocap.labels.index(s) for s in skull]
    centre = head_pose_centre(package)
    n = package.n_parameters

    def replayed(k):
        """The skull fleshpoints of frame k on the replayed (articulated, then posed) package."""
        shape = package.articulate(track.values[k, :n])
        on_face = place(shape, package.faces, loc[:, 0].astype(np.int64), loc[:, 1:])
        return apply_pose(on_face, pose_matrix(*track.values[k, n:], centre=centre))

    # The head's motion from the neutral frame, in the capture and in the replay.
    neutral = package.provenance["session"]["neutral_frame"]
    start_room, start_replay = mocap.points[neutral, index], replayed(neutral)
    error, moved = [], []
    for k in range(track.n_samples):
        room = mocap.points[k, index]
        ok = np.isfinite(room).all(axis=1) & np.isfinite(start_room).all(axis=1)
        captured = rigid_fit(start_room[ok], room[ok])[0]
        error.append(_angle(captured, rigid_fit(start_replay[ok], replayed(k)[ok])[0]))
        moved.append(_angle(captured, np.eye(3)))
    assert max(error) < 1.0, max(error)
    assert max(moved) > 5.0, max(moved)  # the capture's head does turn (up to about 10 degrees)
