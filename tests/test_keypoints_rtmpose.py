"""RTMPose / YOLOX keypoint source: the whole decode path through onnxruntime.

The ONNX models are built here (``dodgelab.perception.keypoints.testmodels``, opset 17)
with the exact RTMPose (``input`` [1,3,256,192] -> ``simcc_x`` [1,17,384], ``simcc_y``
[1,17,512]) and YOLOX (``dets`` [1,N,5] + ``labels`` [1,N], or a raw grid) signatures.
Expected image-space keypoints are computed independently: mmpose's 3-point warp matrix
(``cv2.getAffineTransform``) inverted with ``cv2.invertAffineTransform``.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

import cv2  # noqa: E402

from dodgelab.errors import EncodingError, InputNotFoundError, UsageError  # noqa: E402
from dodgelab.perception.keypoints import testmodels as tm  # noqa: E402
from dodgelab.perception.keypoints.detector import PersonDetector, box_iou, nms  # noqa: E402
from dodgelab.perception.keypoints.rtmpose import (  # noqa: E402
    IouTracker,
    RtmPoseModel,
    RtmPoseSource,
    crop_affine,
    simcc_decode,
)
from dodgelab.types import RgbdFrame  # noqa: E402

MEAN = np.array([123.675, 116.28, 103.53])
STD = np.array([58.395, 57.12, 57.375])


# --- independent reference (mmpose / the contract, written out again) ------------------

def ref_center_scale(bbox, aspect):
    """mmpose bbox_xyxy2cs(padding=1.25) then _fix_aspect_ratio."""
    x1, y1, x2, y2 = bbox
    c = np.array([(x1 + x2) / 2, (y1 + y2) / 2])
    w, h = (x2 - x1) * 1.25, (y2 - y1) * 1.25
    if w > h * aspect:
        h = w / aspect
    else:
        w = h * aspect
    return c, np.array([w, h])


def mmpose_warp(center, scale, out_wh):
    """mmpose get_warp_matrix(rot=0): three points, cv2.getAffineTransform."""
    src_w = scale[0]
    dst_w, dst_h = out_wh

    def third(a, b):
        d = a - b
        return b + np.array([-d[1], d[0]])

    src = np.zeros((3, 2))
    dst = np.zeros((3, 2))
    src[0] = center
    src[1] = center + np.array([0.0, -0.5 * src_w])
    src[2] = third(src[0], src[1])
    dst[0] = [dst_w * 0.5, dst_h * 0.5]
    dst[1] = dst[0] + np.array([0.0, -0.5 * dst_w])
    dst[2] = third(dst[0], dst[1])
    return cv2.getAffineTransform(src.astype(np.float32), dst.astype(np.float32))


def ref_keypoints(bbox, bins_x, bins_y, input_wh=(192, 256), split=2.0):
    """Image pixels of SimCC bins for a person box, through the inverted mmpose warp."""
    c, s = ref_center_scale(bbox, input_wh[0] / input_wh[1])
    Minv = cv2.invertAffineTransform(mmpose_warp(c, s, input_wh)).astype(np.float64)
    crop = np.stack([np.asarray(bins_x) / split, np.asarray(bins_y) / split], 1)
    return crop @ Minv[:, :2].T + Minv[:, 2]


def frame(rgb, stamp=1):
    return RgbdFrame(stamp_ns=stamp, rgb=rgb, depth_m=None, camera=None, T_world_cam=None)


def noise_image(h=480, w=640, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def peaks():
    rng = np.random.default_rng(42)
    return rng.integers(20, 364, 17), rng.integers(20, 492, 17)


@pytest.fixture(scope="module")
def pose_path(tmp_path_factory, peaks):
    d = tmp_path_factory.mktemp("pose")
    return tm.rtmpose_constant_model(d / "rtmpose.onnx", *peaks)


# --- the exact RTMPose signature, known peaks --------------------------------------------

def test_test_model_has_exact_rtmpose_signature(pose_path):
    import onnxruntime as ort

    s = ort.InferenceSession(str(pose_path), providers=["CPUExecutionProvider"])
    assert [(i.name, i.shape) for i in s.get_inputs()] == [("input", [1, 3, 256, 192])]
    assert [(o.name, o.shape) for o in s.get_outputs()] == [
        ("simcc_x", [1, 17, 384]), ("simcc_y", [1, 17, 512])]


@pytest.mark.parametrize("img_hw, det_box_canvas", [
    ((480, 640), (212.0, 40.0, 391.0, 455.0)),      # ratio 1: boxes pass through
    ((720, 1280), (100.0, 50.0, 300.0, 350.0)),     # ratio 0.5: boxes divided by 0.5
    ((480, 640), (10.0, 200.0, 630.0, 300.0)),      # very wide box: aspect grows h
])
def test_known_peaks_recovered_through_detector(tmp_path, pose_path, peaks, img_hw,
                                                det_box_canvas):
    det = tm.yolox_nms_model(tmp_path / "det.onnx", [det_box_canvas], [0.9])
    src = RtmPoseSource(pose_path, det_model=det)
    kp = src(frame(noise_image(*img_hw), stamp=77))
    assert kp is not None and kp.stamp_ns == 77 and len(kp.persons) == 1
    ratio = min(640 / img_hw[0], 640 / img_hw[1])
    bbox_img = np.array(det_box_canvas) / ratio
    want = ref_keypoints(bbox_img, *peaks)
    err = np.abs(kp.persons[0].uv - want).max()
    assert err <= 0.5, err
    assert err < 1e-3  # in fact only float rounding (measured ~1e-13)
    np.testing.assert_allclose(kp.persons[0].score, 0.5 * (0.9 + 0.8), atol=1e-6)
    assert src.last_box_origin == "detector"
    assert kp.latency_ms > 0


def test_input_size_and_split_ratio_read_from_session(tmp_path):
    rng = np.random.default_rng(3)
    H, W, r = 384, 288, 3.0  # a 384x288 model with split ratio 3
    bx, by = rng.integers(0, int(W * r), 17), rng.integers(0, int(H * r), 17)
    p = tm.rtmpose_constant_model(tmp_path / "big.onnx", bx, by, input_hw=(H, W),
                                  split_ratio=r)
    model = RtmPoseModel(p)
    assert model.input_wh == (W, H)
    box = np.array([100.0, 80.0, 260.0, 420.0])
    uv, score = model(noise_image(), box)
    want = ref_keypoints(box, bx, by, input_wh=(W, H), split=r)
    assert np.abs(uv - want).max() < 1e-2


def test_aspect_ratio_fix_grows_the_short_side(pose_path):
    model = RtmPoseModel(pose_path)
    img = noise_image()
    for box in ([0, 0, 400, 100], [0, 0, 50, 400], [10, 10, 160, 210]):
        _, c, s = model.preprocess(img, np.array(box, float))
        w, h = (box[2] - box[0]) * 1.25, (box[3] - box[1]) * 1.25
        assert s[0] / s[1] == pytest.approx(0.75, rel=1e-12)
        assert s[0] >= w - 1e-9 and s[1] >= h - 1e-9
        assert min(abs(s[0] - w), abs(s[1] - h)) < 1e-9  # one side kept, the other grown
        np.testing.assert_allclose(c, [(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])


def test_crop_matrix_and_tensor_match_mmpose_warp(pose_path):
    model = RtmPoseModel(pose_path)
    yy, xx = np.mgrid[0:480, 0:640]
    rgb = np.stack([xx % 256, yy % 256, (xx + yy) // 5 % 256], -1).astype(np.uint8)
    box = np.array([150.0, 60.0, 330.0, 430.0])
    x, c, s = model.preprocess(rgb, box)
    M_ref = mmpose_warp(*ref_center_scale(box, 0.75), (192, 256))
    np.testing.assert_allclose(crop_affine(c, s, (192, 256)), M_ref, atol=1e-4)
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    crop = cv2.warpAffine(bgr, M_ref, (192, 256), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    want = ((crop - MEAN) / STD).transpose(2, 0, 1)[None].astype(np.float32)
    assert x.shape == (1, 3, 256, 192) and x.dtype == np.float32
    diff = np.abs(x - want)
    assert np.median(diff) < 1e-5 and diff.max() < 3 / 57.0  # a few 1-level roundings
    # the box reaches outside the image here? no; use one that does: zero border
    x2, _, _ = model.preprocess(rgb, np.array([-300.0, -300.0, -100.0, -100.0]))
    np.testing.assert_allclose(x2[0, :, 0, 0], (0 - MEAN) / STD, rtol=1e-6)


def test_dot_model_checks_forward_crop_colour_order_and_inverse(tmp_path):
    """The model finds the brightest channel-0 pixel of the crop: BGR means blue."""
    pose = tm.dot_pose_model(tmp_path / "dot.onnx")
    # k = 1: padded box (192, 256) centred on (320, 240): crop = image shifted by (-224, -112)
    box = [320 - 76.8, 240 - 102.4, 320 + 76.8, 240 + 102.4]
    det = tm.yolox_nms_model(tmp_path / "det.onnx", [box], [0.95])
    src = RtmPoseSource(pose, det_model=det)
    img = np.zeros((480, 640, 3), np.uint8)
    img[250, 331] = (0, 0, 255)  # blue dot (RGB)
    img[200, 290] = (255, 0, 0)  # red dot: what an RGB-ordered input would find
    img[300, 350] = (0, 255, 0)
    kp = src(frame(img))
    assert kp is not None
    np.testing.assert_allclose(kp.persons[0].uv, np.tile([331.0, 250.0], (17, 1)), atol=1e-6)

    # zoomed out (k = 0.5): a blurred blue blob at a sub-pixel spot, error <= 0.5 / k
    box2 = [320 - 153.6, 240 - 204.8, 320 + 153.6, 240 + 204.8]
    det2 = tm.yolox_nms_model(tmp_path / "det2.onnx", [box2], [0.95])
    src2 = RtmPoseSource(pose, det_model=det2)
    yy, xx = np.mgrid[0:480, 0:640]
    u0, v0 = 287.3, 301.8
    blob = 255 * np.exp(-((xx - u0) ** 2 + (yy - v0) ** 2) / (2 * 3.0**2))
    img2 = np.zeros((480, 640, 3), np.uint8)
    img2[..., 2] = np.round(blob).astype(np.uint8)
    kp2 = src2(frame(img2))
    assert np.abs(kp2.persons[0].uv - [u0, v0]).max() <= 1.0


def test_multi_person_and_track_ids_persist(tmp_path, pose_path, peaks):
    a = [40.0, 60.0, 200.0, 420.0]
    b = [380.0, 50.0, 560.0, 440.0]
    src = RtmPoseSource(pose_path, det_model=tm.yolox_nms_model(
        tmp_path / "d1.onnx", [a, b], [0.9, 0.8]))
    img = noise_image()
    k1 = src(frame(img, 1))
    assert [p.track_id for p in k1.persons] == [0, 1]
    for p, box in zip(k1.persons, (a, b), strict=True):
        assert np.abs(p.uv - ref_keypoints(box, *peaks)).max() < 1e-2
    # next frame: both moved 8 px, detector lists them in the other order (b scores higher)
    a2 = [x + 8 for x in a]
    b2 = [x - 8 for x in b]
    src.detector = PersonDetector(tm.yolox_nms_model(tmp_path / "d2.onnx", [a2, b2],
                                                     [0.7, 0.95]))
    k2 = src(frame(img, 2))
    by_id = {p.track_id: p for p in k2.persons}
    assert sorted(by_id) == [0, 1]
    assert np.abs(by_id[0].uv - ref_keypoints(a2, *peaks)).max() < 1e-2
    assert np.abs(by_id[1].uv - ref_keypoints(b2, *peaks)).max() < 1e-2
    # a newcomer far from both gets a fresh id; the others keep theirs
    c = [250.0, 300.0, 330.0, 470.0]
    src.detector = PersonDetector(tm.yolox_nms_model(tmp_path / "d3.onnx", [a2, c, b2],
                                                     [0.9, 0.9, 0.9]))
    k3 = src(frame(img, 3))
    ids = {p.track_id: p for p in k3.persons}
    assert sorted(ids) == [0, 1, 2]
    assert np.abs(ids[2].uv - ref_keypoints(c, *peaks)).max() < 1e-2
    # without the detector, each person is cropped from its own previous keypoints and
    # keeps its id
    src.detector = None
    k4 = src(frame(img, 4))
    assert src.last_box_origin == "previous"
    assert sorted(p.track_id for p in k4.persons) == [0, 1, 2]
    prev = {p.track_id: p for p in k3.persons}
    for p in k4.persons:  # the crop follows the person: keypoints stay near the old ones
        assert np.median(np.abs(p.uv - prev[p.track_id].uv)) < 40
    src.reset()
    src.detector = PersonDetector(tmp_path / "d3.onnx")
    assert [p.track_id for p in src(frame(img, 5)).persons] == [0, 1, 2]


def test_two_crops_of_one_person_are_reported_once(tmp_path, pose_path):
    a = [40.0, 60.0, 200.0, 420.0]
    a_dup = [42.0, 61.0, 201.0, 423.0]
    det = tm.yolox_nms_model(tmp_path / "d.onnx", [a, a_dup], [0.9, 0.85])
    kp = RtmPoseSource(pose_path, det_model=det)(frame(noise_image()))
    assert len(kp.persons) == 1


def test_no_detection_returns_none(tmp_path, pose_path):
    img = noise_image()
    # below the score threshold, or not a person (label 1): nothing to crop
    det = tm.yolox_nms_model(tmp_path / "d.onnx", [[10, 10, 200, 300], [300, 10, 500, 300]],
                             [0.2, 0.9], labels=[0, 1])
    src = RtmPoseSource(pose_path, det_model=det)
    assert src(frame(img)) is None
    # no boxes at all (N = 0)
    empty = tm.yolox_nms_model(tmp_path / "e.onnx", np.zeros((0, 4)), np.zeros(0))
    assert RtmPoseSource(pose_path, det_model=empty)(frame(img)) is None
    # no image
    assert RtmPoseSource(pose_path)(frame(None)) is None
    # a pose model whose every peak is <= 0: all keypoints invalid -> nobody
    sx = np.full((1, 17, 384), -1.0, np.float32)
    sy = np.full((1, 17, 512), -2.0, np.float32)
    neg = tm.constant_model(tmp_path / "neg.onnx", {"simcc_x": sx, "simcc_y": sy})
    assert RtmPoseSource(neg)(frame(img)) is None
    uv, score = RtmPoseModel(neg)(img, np.array([0, 0, 640, 480.0]))
    assert (uv == -1).all() and (score == 0).all()


def test_simcc_decode_rule():
    sx = np.zeros((3, 10))
    sy = np.zeros((3, 12))
    sx[0, 7], sy[0, 3] = 0.6, 0.2      # score = mean of the two maxima
    sx[1, 2], sy[1, 11] = 1.5, 1.7     # > 1 (not a probability)
    sx[2] -= 1.0                      # all <= 0: invalid
    sy[2] -= 1.0
    locs, score = simcc_decode(sx, sy, 2.0)
    np.testing.assert_allclose(locs[0], [3.5, 1.5])
    np.testing.assert_allclose(locs[1], [1.0, 5.5])
    np.testing.assert_allclose(score[:2], [0.4, 1.6])
    np.testing.assert_allclose(locs[2], [-1, -1])


def test_boxes_from_previous_keypoints(tmp_path, pose_path, peaks):
    src = RtmPoseSource(pose_path)  # no detector
    img = noise_image()
    k1 = src(frame(img, 1))
    assert src.last_box_origin == "full_frame"
    np.testing.assert_allclose(k1.persons[0].uv, ref_keypoints([0, 0, 640, 480], *peaks),
                               atol=1e-2)
    # next frame: the box of the confident keypoints, grown 1.25 about its centre, clipped
    p = k1.persons[0]
    ok = p.score >= src.min_score
    lo, hi = p.uv[ok].min(0), p.uv[ok].max(0)
    c, half = (lo + hi) / 2, (hi - lo) / 2 * 1.25
    want_box = np.r_[np.maximum(c - half, 0), np.minimum(c + half, [640, 480])]
    boxes, origin = src.person_boxes(img)
    assert origin == "previous"
    np.testing.assert_allclose(boxes[0], want_box, atol=1e-9)
    k2 = src(frame(img, 2))
    assert src.last_box_origin == "previous"
    np.testing.assert_allclose(k2.persons[0].uv, ref_keypoints(want_box, *peaks), atol=1e-2)
    assert k2.persons[0].track_id == 0


def test_full_frame_fallback_when_every_track_is_lost(tmp_path):
    # keypoints inside the middle of the crop, so the previous box is a small central one
    bins_x = np.linspace(150, 230, 17).astype(int)
    bins_y = np.linspace(200, 310, 17).astype(int)
    src = RtmPoseSource(tm.gated_pose_model(tmp_path / "g.onnx", bins_x, bins_y))
    bright = np.full((480, 640, 3), 255, np.uint8)
    k1 = src(frame(bright, 1))
    assert k1 is not None and src.last_box_origin == "full_frame"
    prev_box, _ = src.person_boxes(bright)
    # frame 2: only the top-left corner is bright, outside the previous box: lost there,
    # found again by the full-frame crop in the same frame
    img = np.zeros_like(bright)
    img[:20, :20] = 255
    assert prev_box[0, 0] > 20 and prev_box[0, 1] > 20
    k2 = src(frame(img, 2))
    assert k2 is not None and src.last_box_origin == "full_frame"
    np.testing.assert_allclose(k2.persons[0].uv,
                               ref_keypoints([0, 0, 640, 480], bins_x, bins_y), atol=1e-2)
    # nothing bright at all: nobody, and the next frame starts from the full frame again
    assert src(frame(np.zeros_like(bright), 3)) is None
    assert src.person_boxes(bright)[1] == "full_frame"


def test_raw_yolox_grid_output_is_decoded_with_nms(tmp_path, pose_path, peaks):
    H = W = 640
    strides = (8, 16, 32)
    offsets, o = {}, 0
    for s in strides:
        offsets[s] = o
        o += (H // s) * (W // s)
    raw = np.zeros((1, o, 6), np.float32)  # 1 class: 4 box + objectness + person

    def put(s, gx, gy, box, obj, cls):
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        w, h = box[2] - box[0], box[3] - box[1]
        row = offsets[s] + gy * (W // s) + gx
        raw[0, row] = [cx / s - gx, cy / s - gy, np.log(w / s), np.log(h / s), obj, cls]

    a = (100.0, 40.0, 260.0, 420.0)
    put(16, 11, 14, a, 0.95, 0.9)                              # person a
    put(8, 22, 28, (104.0, 44.0, 262.0, 418.0), 0.9, 0.8)      # duplicate of a: suppressed
    b = (400.0, 100.0, 560.0, 460.0)
    put(32, 15, 8, b, 0.9, 0.7)                                 # person b
    put(8, 70, 10, (560.0, 60.0, 600.0, 120.0), 0.5, 0.4)     # 0.2 < 0.3: dropped
    det = tm.constant_model(tmp_path / "raw.onnx", {"output": raw},
                            input_name="images", input_shape=(1, 3, H, W))
    d = PersonDetector(det)
    assert d.mode == "raw"
    img = noise_image(960, 1280)  # ratio 0.5
    boxes, scores = d(img)
    np.testing.assert_allclose(boxes, [np.array(a) * 2, np.array(b) * 2], atol=1e-3)
    np.testing.assert_allclose(scores, [0.95 * 0.9, 0.9 * 0.7], rtol=1e-5)
    kp = RtmPoseSource(pose_path, det_model=det)(frame(img))
    assert len(kp.persons) == 2
    assert np.abs(kp.persons[0].uv - ref_keypoints(np.array(a) * 2, *peaks)).max() < 1e-2


def test_detector_letterbox_and_normalisation_variants(tmp_path):
    det = tm.yolox_nms_model(tmp_path / "d.onnx", [[0, 0, 10, 10]], [0.9])
    img = noise_image(480, 320, seed=5)  # portrait: ratio = min(640/480, 640/320) = 4/3
    x, ratio = PersonDetector(det).preprocess(img)
    assert ratio == pytest.approx(4 / 3)
    bgr = cv2.resize(cv2.cvtColor(img, cv2.COLOR_RGB2BGR), (426, 640),
                     interpolation=cv2.INTER_LINEAR)
    assert x.shape == (1, 3, 640, 640)
    np.testing.assert_array_equal(x[0, :, :640, :426], bgr.transpose(2, 0, 1))  # raw 0-255
    assert (x[0, :, :, 426:] == 114).all()
    xr, _ = PersonDetector(det, kind="rtmdet").preprocess(img)
    mean = np.array([103.53, 116.28, 123.675])[:, None, None]
    std = np.array([57.375, 57.12, 58.395])[:, None, None]
    np.testing.assert_allclose(xr[0], (x[0] - mean) / std, rtol=1e-5, atol=1e-5)
    with pytest.raises(UsageError, match="yolox"):
        PersonDetector(det, kind="ssd")  # type: ignore[arg-type]


def test_deterministic_repeat(pose_path, tmp_path):
    det = tm.yolox_nms_model(tmp_path / "d.onnx", [[50, 50, 300, 400]], [0.9])
    img = noise_image()
    runs = []
    for _ in range(2):
        src = RtmPoseSource(pose_path, det_model=det)
        runs.append([src(frame(img, i)).persons[0].uv.copy() for i in range(3)])
    for u, v in zip(*runs, strict=True):
        np.testing.assert_array_equal(u, v)


# --- boxes, NMS, tracker ---------------------------------------------------------------

def test_box_iou_nms_and_greedy_tracker():
    a = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]], float)
    iou = box_iou(a, a)
    assert iou[0, 1] == pytest.approx(50 / 150) and iou[0, 2] == 0 and iou[2, 2] == 1
    assert list(nms(a, np.array([0.5, 0.9, 0.1]), 0.3)) == [1, 2]
    assert list(nms(a, np.array([0.5, 0.9, 0.1]), 0.4)) == [1, 0, 2]
    t = IouTracker(0.3)
    assert t.assign(a) == [0, 1, 2]
    # box 0 shifted right now overlaps old 1 better than old 0: greedy takes the best pair
    assert t.assign(np.array([[6, 0, 16, 10], [21, 20, 31, 30]], float)) == [1, 2]
    assert t.assign(np.zeros((0, 4))) == []
    assert t.assign(a[:1]) == [3]


# --- errors: missing files and signature mismatches ---------------------------------------

def one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def test_missing_and_unreadable_model_files(tmp_path, pose_path):
    with pytest.raises(InputNotFoundError) as e:
        RtmPoseSource(tmp_path / "nope.onnx")
    assert "nope.onnx" in one_line(e)
    with pytest.raises(InputNotFoundError) as e:
        RtmPoseSource(pose_path, det_model=tmp_path / "nodet.onnx")
    assert "detector" in one_line(e)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"this is not a protobuf")
    with pytest.raises(UsageError) as e:
        RtmPoseSource(junk)
    assert "cannot load pose model" in one_line(e)
    with pytest.raises(UsageError, match="provider"):
        RtmPoseSource(pose_path, providers=["NoSuchExecutionProvider"])


def test_pose_signature_mismatches(tmp_path):
    cls = tm.constant_model(tmp_path / "cls.onnx", {"logits": np.zeros((1, 1000), np.float32)},
                            input_shape=(1, 3, 224, 224))
    with pytest.raises(UsageError) as e:
        RtmPoseSource(cls)
    msg = one_line(e)
    assert "simcc_x" in msg and "logits[1,1000]" in msg
    sx, sy = tm.simcc_peaks(np.zeros(133), np.zeros(133), 384, 512)
    wb = tm.constant_model(tmp_path / "wb.onnx", {"simcc_x": sx, "simcc_y": sy})
    with pytest.raises(UsageError, match="133 keypoints"):
        RtmPoseSource(wb)
    sx, sy = tm.simcc_peaks(np.zeros(17), np.zeros(17), 384, 256)
    ratio = tm.constant_model(tmp_path / "ratio.onnx", {"simcc_x": sx, "simcc_y": sy})
    with pytest.raises(UsageError, match="split ratios"):
        RtmPoseSource(ratio)
    sx, sy = tm.simcc_peaks(np.zeros(17), np.zeros(17), 384, 512)
    gray = tm.constant_model(tmp_path / "gray.onnx", {"simcc_x": sx, "simcc_y": sy},
                             input_shape=(1, 1, 256, 192))
    with pytest.raises(UsageError, match="3 channels"):
        RtmPoseSource(gray)


def test_detector_signature_mismatch(tmp_path, pose_path):
    bad = tm.constant_model(tmp_path / "bad.onnx", {"boxes": np.zeros((1, 4, 4), np.float32),
                                                    "scores": np.zeros((1, 4, 3), np.float32)},
                            input_shape=(1, 3, 640, 640))
    with pytest.raises(UsageError) as e:
        RtmPoseSource(pose_path, det_model=bad)
    assert "dets [1,N,5]" in one_line(e)
    raw = tm.constant_model(tmp_path / "raw.onnx", {"out": np.zeros((1, 100, 85), np.float32)},
                            input_shape=(1, 3, 640, 640))
    with pytest.raises(UsageError, match="8400"):
        PersonDetector(raw)
    # a pose model given as the detector
    with pytest.raises(UsageError, match="detector model"):
        PersonDetector(pose_path)


def test_bad_image_is_an_encoding_error(pose_path):
    with pytest.raises(EncodingError):
        RtmPoseSource(pose_path)(frame(np.zeros((480, 640), np.uint8)))
