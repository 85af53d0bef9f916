"""Decoding ROS messages to numpy: every supported encoding and the failure modes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dodgelab.errors import EncodingError
from dodgelab.log import decode
from dodgelab.log.msgs import MsgFactory

F = MsgFactory()
RNG = np.random.default_rng(0)


def _img(arr, enc, step=None, bigendian=False):
    m = F.image(1, "cam", arr, enc)
    if bigendian:
        a = np.ascontiguousarray(arr).astype(arr.dtype.newbyteorder(">"))
        m.data = a.view(np.uint8).reshape(-1)
        m.is_bigendian = 1
    if step is not None:  # pad each row to `step` bytes
        rows = np.asarray(m.data).reshape(arr.shape[0], -1)
        pad = np.full((arr.shape[0], step - rows.shape[1]), 7, np.uint8)
        m.data = np.concatenate([rows, pad], axis=1).reshape(-1)
        m.step = step
    return m


def test_rgb8_and_bgr8_give_rgb():
    rgb = RNG.integers(0, 255, (6, 5, 3), dtype=np.uint8)
    assert np.array_equal(decode.color_image(_img(rgb, "rgb8")), rgb)
    assert np.array_equal(decode.color_image(_img(rgb[..., ::-1].copy(), "bgr8")), rgb)


def test_mono8_repeated_to_three_channels():
    g = RNG.integers(0, 255, (4, 3), dtype=np.uint8)
    out = decode.color_image(_img(g, "mono8"))
    assert out.shape == (4, 3, 3) and np.array_equal(out[..., 1], g)


def test_16uc1_millimetres_to_metres_with_padded_step():
    d = RNG.integers(0, 10000, (5, 7), dtype=np.uint16)
    m = _img(d, "16UC1", step=7 * 2 + 6)
    out = decode.depth_image(m)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, d / 1000.0, rtol=0, atol=2e-6)


def test_16uc1_big_endian():
    d = RNG.integers(0, 60000, (3, 4), dtype=np.uint16)
    out = decode.depth_image(_img(d, "16UC1", bigendian=True))
    np.testing.assert_allclose(out, d / 1000.0, atol=1e-6)


def test_32fc1_metres_nan_to_zero():
    d = RNG.uniform(0.5, 8, (4, 4)).astype(np.float32)
    d[1, 1] = np.nan
    d[2, 2] = -1.0
    out = decode.depth_image(_img(d, "32FC1"))
    assert out[1, 1] == 0 and out[2, 2] == 0
    mask = np.ones_like(d, bool)
    mask[1, 1] = mask[2, 2] = False
    np.testing.assert_array_equal(out[mask], d[mask])


def test_compressed_png_lossless_and_jpeg_close():
    rgb = np.zeros((32, 40, 3), np.uint8)
    rgb[:, :20] = (250, 10, 10)
    rgb[:, 20:] = (10, 200, 30)
    assert np.array_equal(decode.color_image(F.compressed_image(1, "c", rgb, "png")), rgb)
    out = decode.color_image(F.compressed_image(1, "c", rgb, "jpeg"))
    assert np.abs(out.astype(int) - rgb).mean() < 6


def test_compressed_depth_after_12_byte_header():
    d = RNG.integers(0, 9000, (10, 12), dtype=np.uint16)
    out = decode.depth_image(F.compressed_depth(1, "c", d))
    np.testing.assert_allclose(out, d / 1000.0, atol=1e-6)


def test_unknown_encoding_one_line_error():
    m = _img(np.zeros((2, 2, 3), np.uint8), "rgb8")
    m.encoding = "yuv422"
    with pytest.raises(EncodingError, match="unknown image encoding 'yuv422'"):
        decode.color_image(m, "/cam")


def test_size_inconsistent_with_data():
    m = _img(np.zeros((4, 4, 3), np.uint8), "rgb8")
    m.height = 8
    with pytest.raises(EncodingError, match="inconsistent"):
        decode.color_image(m, "/cam")


def test_undecodable_jpeg():
    m = F.compressed_image(1, "c", np.zeros((8, 8, 3), np.uint8), "jpeg")
    m.data = np.frombuffer(b"\xff\xd8garbage", np.uint8)
    with pytest.raises(EncodingError, match="does not decode"):
        decode.color_image(m, "/cam")


def test_camera_info_roundtrip():
    from dodgelab.types import CameraModel

    K = np.array([[380.0, 0, 320.5], [0, 379.0, 241.0], [0, 0, 1]])
    cam = decode.camera_info(F.camera_info(5, CameraModel(640, 480, K, np.arange(5.0))))
    assert cam.width == 640 and cam.height == 480
    np.testing.assert_array_equal(cam.K, K)
    np.testing.assert_array_equal(cam.D, np.arange(5.0))


def test_pose_variants():
    p, q = np.array([1.0, 2, 3]), np.array([0, 0, np.sin(0.3), np.cos(0.3)])
    for msg in (F.pose_stamped(7, "world", p, q), F.odometry(7, "world", "uav", p, q),
                F.transform_stamped(7, "world", "uav", p, q)):
        t, pp, qq = decode.pose(msg)
        assert t == 7
        np.testing.assert_allclose(pp, p)
        np.testing.assert_allclose(qq, q)
    t, pp, qq = decode.pose(F.point_stamped(9, "world", p))
    assert t == 9 and np.allclose(pp, p) and np.allclose(qq, [0, 0, 0, 1])


def test_cv2_available_for_png16():
    ok, _ = cv2.imencode(".png", np.zeros((2, 2), np.uint16))
    assert ok
