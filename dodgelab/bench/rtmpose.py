"""``rtmpose_prepost``: RTMPose pre- and post-processing around the network.

Per frame (640x480 RGB, two people from a YOLOX-with-NMS detector): detector letterbox
and box decoding, for each person the aspect-fixed affine crop + normalisation and the
SimCC decode + inverse mapping, then de-duplication and track-id matching. Both
``session.run`` calls are excluded: their outputs are computed once beforehand. The
ONNX models are the tiny test models of :mod:`dodgelab.perception.keypoints.testmodels`
(needs the ``onnx`` test extra), built in the scratch directory.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from dodgelab.bench import BenchContext, benchmark, time_calls


@benchmark("rtmpose_prepost")
def rtmpose_prepost(ctx: BenchContext) -> dict[str, Any]:
    from dodgelab.perception.keypoints import testmodels as tm
    from dodgelab.perception.keypoints.rtmpose import RtmPoseSource

    ctx.scratch.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=ctx.scratch) as tmp:
        d = Path(tmp)
        rng = np.random.default_rng(0)
        pose = tm.rtmpose_constant_model(d / "pose.onnx", rng.integers(40, 344, 17),
                                         rng.integers(40, 472, 17))
        boxes = [[60.0, 40.0, 260.0, 460.0], [360.0, 30.0, 580.0, 470.0]]
        det = tm.yolox_nms_model(d / "det.onnx", boxes, [0.9, 0.8])
        src = RtmPoseSource(pose, det_model=det)
        rgb = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)

        detector, model = src.detector, src.pose
        assert detector is not None
        x_det, ratio = detector.preprocess(rgb)
        det_out = detector.session.run(detector.output_names, {detector.input_name: x_det})
        x_pose, _, _ = model.preprocess(rgb, np.array(boxes[0]))
        pose_out = model.run(x_pose)

        def frame_prepost() -> None:
            x, r = detector.preprocess(rgb)
            person_boxes, _ = detector.postprocess(det_out, r)
            found = []
            for box in person_boxes:
                _, c, s = model.preprocess(rgb, box)
                found.append(model.postprocess(pose_out, c, s))
            src._identify(found)

        def one_person() -> None:
            _, c, s = model.preprocess(rgb, np.array(boxes[0]))
            model.postprocess(pose_out, c, s)

        n = 30 if ctx.quick else 500
        res = time_calls(frame_prepost, n=n, warmup=5)
        person = time_calls(one_person, n=n, warmup=5)
        res.update({"persons": 2, "image": "640x480", "pose_input": "256x192",
                    "per_person_p50_ms": person["p50_ms"],
                    "per_person_p95_ms": person["p95_ms"]})
        return res
