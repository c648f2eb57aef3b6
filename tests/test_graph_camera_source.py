"""Camera tracks in the graph: the shared smart-factor bookkeeping (cap, replacement slots, freezing) and the
camera source (factors only while the tracker is healthy, bounded per keyframe, never worse on a benign run)."""
import numpy as np
import pytest

from hybrid_tio.core.conventions import make_T
from hybrid_tio.core.events import EventType
from hybrid_tio.core.sensors import CameraSensor
from hybrid_tio.core.sequence import Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.eval.metrics import evaluate_result
from hybrid_tio.factors.graph.camera_config import CameraFactorConfig
from hybrid_tio.factors.graph.camera_source import CameraSource
from hybrid_tio.factors.graph.fusion import fuse
from hybrid_tio.factors.graph_config import GraphConfig
from hybrid_tio.factors.oracle import oracle_relative_poses
from hybrid_tio.factors.smart_tracks import SmartFactorSettings, SmartTracks, Track
from hybrid_tio.factors.smoother import X
from tests.support.sequences import write_moving_sequence

CAM = CameraSensor(rate_hz=15.0, width=64, height=48, intrinsics=[32.0, 32.0, 32.0, 24.0],
                   T_body_sensor=make_T(np.eye(3), [0.1, 0.0, 0.0]))


def _pts(n: int) -> np.ndarray:
    return np.arange(2 * n, dtype=np.float64).reshape(n, 2) + 10.0


def test_smart_tracks_cap_the_factors_longest_first_and_replace_them_by_their_slots():
    st = SmartTracks(CAM, SmartFactorSettings(1.0, 20.0, 0.01, min_track_keyframes=2), X, max_factors=2)
    import gtsam

    def observe(k, ids, in_window=lambda j: True):
        g = gtsam.NonlinearFactorGraph()
        remove = st.observe(g, k, np.array(ids), _pts(len(ids)), in_window)
        return g, remove

    g, remove = observe(0, [1, 2, 3])
    assert g.size() == 0 and remove == []  # one observation each: no factor yet
    g, remove = observe(1, [1, 2, 3, 4])
    assert g.size() == 2 and remove == []  # three tracks qualify, the cap keeps tracks 1 and 2 (ties by id)
    assert [list(g.at(i).keys()) for i in range(2)] == [[X(0), X(1)]] * 2
    st.placed([10, 11])
    g, remove = observe(2, [1, 3, 4])  # track 2 ended: its factor stays in the graph
    assert remove == [10]  # track 1 is rebuilt (its old factor goes); track 3 had none
    assert [list(g.at(i).keys()) for i in range(2)] == [[X(0), X(1), X(2)]] * 2  # tracks 1 and 3
    st.placed([20, 21])
    assert sorted(st.live_slots()) == [20, 21]
    g, remove = observe(3, [1, 3, 4], in_window=lambda j: j != 0)  # key 0 is about to leave the window
    assert g.size() == 1 and remove == [] and sorted(st.live_slots()) == []  # 1 and 3 frozen; 4 rebuilt
    with pytest.raises(ValueError):
        st.placed([30, 31])  # one factor was added, not two


def test_a_refresh_of_two_rebuilds_every_other_keyframe_and_once_more_when_a_track_ends():
    import gtsam

    st = SmartTracks(CAM, SmartFactorSettings(1.0, 20.0, 0.01, min_track_keyframes=2, refresh_keyframes=2), X)
    built = []
    for k, ids in enumerate([[1, 2], [1, 2], [1, 2], [1, 2], [1], [1]]):  # track 2 ends after keyframe 3
        g = gtsam.NonlinearFactorGraph()
        remove = st.observe(g, k, np.array(ids), _pts(len(ids)), lambda j: True)
        built.append(([len(g.at(i).keys()) for i in range(g.size())], len(remove)))
        st.placed(list(range(100 * k, 100 * k + g.size())))
    # observations 2 and 4 rebuild (replacing the factor of 2 at 4); track 2's 4 observations are all in its factor
    # when it ends, track 1 gets its 6th observation at keyframe 5
    assert built == [([], 0), ([2, 2], 0), ([], 0), ([4, 4], 2), ([], 0), ([6], 1)]
    st = SmartTracks(CAM, SmartFactorSettings(1.0, 20.0, 0.01, min_track_keyframes=2, refresh_keyframes=2), X)
    sizes = []
    for k, ids in enumerate([[1], [1], [1], [3]]):  # track 1 ends after keyframe 2, one observation not in its factor
        g = gtsam.NonlinearFactorGraph()
        st.observe(g, k, np.array(ids), _pts(len(ids)), lambda j: True)
        sizes.append([len(g.at(i).keys()) for i in range(g.size())])
        st.placed(list(range(100 * k, 100 * k + g.size())))
    assert sizes == [[], [2], [], [3]]  # the final rebuild at keyframe 3 holds keyframes 0, 1 and 2


def test_smart_factor_linearisation_modes_share_error_and_information_but_not_the_factor_form():
    """Two cameras 1 m apart see a point 4 m ahead: every mode has the same reprojection error and the same
    information on the poses (the point's Schur complement, rank 1: 2 views x 2 rows - 3 point dof); HESSIAN
    (the VIO's) stores it as a Hessian factor, the graph's default JACOBIAN_SVD as that one Jacobian row."""
    import gtsam

    assert CameraFactorConfig().linearization == "JACOBIAN_SVD"
    cam = CameraSensor(rate_hz=15.0, width=64, height=48, intrinsics=[32.0, 32.0, 32.0, 24.0],
                       T_body_sensor=np.eye(4))
    point = gtsam.Point3(0.2, -0.1, 4.0)
    poses = [gtsam.Pose3(), gtsam.Pose3(gtsam.Rot3(), gtsam.Point3(1.0, 0.0, 0.0))]
    K = gtsam.Cal3_S2(32.0, 32.0, 0.0, 32.0, 24.0)
    pixels = [gtsam.PinholeCameraCal3_S2(p, K).project(point) + np.array([0.5, -0.25]) * i
              for i, p in enumerate(poses)]
    values = gtsam.Values()
    for i, p in enumerate(poses):
        values.insert(X(i), p)
    error, information, lin = {}, {}, {}
    for mode in ("HESSIAN", "JACOBIAN_SVD", "JACOBIAN_Q"):
        f = SmartTracks(cam, SmartFactorSettings(1.0, 20.0, 0.5, 2, mode), X).factor(Track(obs=list(enumerate(pixels))))
        error[mode], lin[mode] = f.error(values), f.linearize(values)
        information[mode] = lin[mode].information()
    # the 0.25 px vertical offset is off the (horizontal) epipolar line and is split between the views; the 0.5 px
    # horizontal one moves the point in depth: error = 0.5 * 2 * 0.125^2
    assert error["HESSIAN"] == pytest.approx(0.5 * 2 * 0.125**2, rel=1e-3)
    for mode in ("JACOBIAN_SVD", "JACOBIAN_Q"):
        assert error[mode] == pytest.approx(error["HESSIAN"], rel=1e-9)
        np.testing.assert_allclose(information[mode], information["HESSIAN"], rtol=1e-7, atol=1e-9)
    assert np.linalg.matrix_rank(information["HESSIAN"]) == 1
    assert isinstance(lin["HESSIAN"], gtsam.RegularHessianFactor6)
    assert lin["JACOBIAN_SVD"].jacobian()[0].shape == (1, 12)


class _DarkAfter:
    """An image stream that goes black from ``t_ns`` on (the tracker finds no features)."""

    def __init__(self, stream, t_ns: int):
        self.stream, self.t_ns, self.stamps_ns = stream, t_ns, stream.stamps_ns

    def __len__(self) -> int:
        return len(self.stream)

    def load(self, i: int) -> np.ndarray:
        img = self.stream.load(i)
        return np.zeros_like(img) if self.stamps_ns[i] >= self.t_ns else img


@pytest.fixture(scope="module")
def circle(tmp_path_factory):
    return Sequence.open(write_moving_sequence(tmp_path_factory.mktemp("c") / "circle", seconds=4.0))


def _run(seq, source):
    meas = oracle_relative_poses(seq.groundtruth, seq.thermal.stamps_ns, 0.02, 0.02, np.random.default_rng(0))
    res = fuse(seq.imu, seq.sensors.imu, meas, GraphConfig(), sources=(source,) if source else ())
    est = Trajectory(np.array([s.t_ns / 1e9 for s in res.states]), np.array([s.pose for s in res.states]))
    return res, evaluate_result(seq.groundtruth, est).summary()["ate_rmse_m"]


def test_camera_source_adds_bounded_factors_only_while_tracking_is_healthy(circle):
    dark_ns = int(circle.rgb.stamps_ns[0]) + 2_000_000_000
    src = CameraSource(_DarkAfter(circle.rgb, dark_ns), circle.sensors.rgb, circle.imu,
                       CameraFactorConfig(max_landmarks=10))
    res, _ = _run(circle, src)
    (lost,) = [e for e in res.events if e.type is EventType.LOST]
    assert lost.details["camera"] == "rgb" and lost.details["tracked"] == 0
    assert lost.t_s == pytest.approx(dark_ns / 1e9, abs=0.25)  # the first camera keyframe in the dark
    before = [h for h in src.history if h[0] < lost.t_s * 1e9 - 1]
    at = [h for h in src.history if abs(h[0] - lost.t_s * 1e9) < 1]
    after = [h for h in src.history if h[0] > lost.t_s * 1e9 + 1]
    assert sum(h[1] for h in before) > 0 and max(h[1] for h in before) <= 10
    assert at[0][1] == 0 and at[0][2] > 0  # losing track removes the live factors...
    assert after and all(h[1] == 0 and h[2] == 0 for h in after)  # ...and no factor enters while lost
    assert src.fused == sum(h[1] for h in src.history) and src.removed == sum(h[2] for h in src.history)
    assert not src.tracker.frame_ransac  # lost until the end: the frame-to-frame RANSAC is off


def test_graph_with_the_camera_source_matches_or_beats_the_graph_without_it(circle):
    src = CameraSource(circle.rgb, circle.sensors.rgb, circle.imu, CameraFactorConfig())
    _, with_camera = _run(circle, src)
    _, without = _run(circle, None)
    assert src.fused > 0
    # "matches" to 1e-4 of the ATE: the camera's factors change which cliques the partial relinearisation check
    # looks at (and cap the position and velocity thresholds at 0.01), which moves an 8.6 cm ATE by micrometres
    assert with_camera <= without * (1 + 1e-4)


def test_without_relative_poses_the_camera_frames_are_the_keyframes(circle):
    """imu + rgb alone: no relative pose sets the keys, so the camera's frames (keyframe_s apart) must, else no
    keyframe would coincide with a frame and the camera could add nothing."""
    src = CameraSource(circle.rgb, circle.sensors.rgb, circle.imu, CameraFactorConfig())
    stamps = src.keyframe_stamps()
    np.testing.assert_array_equal(stamps, circle.rgb.stamps_ns[::3])  # 15 Hz frames, 0.2 s apart
    res = fuse(circle.imu, circle.sensors.imu, [], GraphConfig(), sources=(src,), keyframes_ns=stamps)
    assert src.fused > 0
    assert {s.t_ns for s in res.states} >= set(stamps.tolist())


def test_a_camera_caps_the_smoothers_position_and_velocity_thresholds(circle):
    """Smart factors re-triangulate at the linearisation point: with a camera source the 0.1 m / 0.1 m s^-1
    defaults drop to the camera's 0.01, and a looser cap than the smoother's own leaves it alone."""
    from hybrid_tio.factors.graph.fusion import smoother_config
    from hybrid_tio.factors.graph_config import SmootherConfig

    base = SmootherConfig()
    assert (base.relinearize_position_threshold_m, base.relinearize_velocity_threshold_mps) == (0.1, 0.1)
    cam = CameraSource(circle.rgb, circle.sensors.rgb, circle.imu, CameraFactorConfig())
    got = smoother_config(base, [cam])
    assert (got.relinearize_position_threshold_m, got.relinearize_velocity_threshold_mps) == (0.01, 0.01)
    assert got.relinearize_threshold == base.relinearize_threshold and smoother_config(base, []) == base
    loose = CameraSource(circle.rgb, circle.sensors.rgb, circle.imu,
                         CameraFactorConfig(relinearize_position_threshold_m=0.5))
    assert smoother_config(base, [loose]).relinearize_position_threshold_m == 0.1
