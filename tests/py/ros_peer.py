#!/usr/bin/env python3
"""Real ROS 2 peer of the `bevheight node` integration tests (tests/it/ros_node.rs).

rclpy (PyPI `ros-jazzy-rclpy`, rmw_fastrtps_cpp) publishes the images, CameraInfo and calls the
parameter services; it also reads /diagnostics and the markers. The PyPI wheels have no
tf2_msgs or vision_msgs, so /tf_static is published and the Detection3DArray / LabelInfo are
received by Cyclone DDS (PyPI `cyclonedds`) with the types written out below from the .msg
definitions: a second, independent implementation of the wire format.

Usage: ros_peer.py SCENARIO SPEC.json   (ROS_DOMAIN_ID is taken from the environment)
Prints `READY` once /tf_static is up and the publishers exist (the test starts the node then),
and finally one JSON object with what it observed.
"""

import json
import math
import os
import sys
import time
from dataclasses import dataclass

import rclpy
import rclpy.parameter
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, DurabilityPolicy
from sensor_msgs.msg import Image, CompressedImage, CameraInfo
from diagnostic_msgs.msg import DiagnosticArray
from visualization_msgs.msg import MarkerArray
from rcl_interfaces.srv import SetParameters
from rcl_interfaces.msg import Parameter, ParameterValue, ParameterType

from cyclonedds.domain import DomainParticipant
from cyclonedds.topic import Topic
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.core import Qos, Policy
from cyclonedds.util import duration
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import int32, uint32, uint16, uint8, float32, float64, sequence, array


# --- ROS 2 wire types for Cyclone DDS (from msg/*.msg; DDS names as rosidl mangles them) ---
@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
class ObjectHypothesis(IdlStruct, typename="vision_msgs::msg::dds_::ObjectHypothesis_"):
    class_id: str
    score: float64


@dataclass
class ObjectHypothesisWithPose(
    IdlStruct, typename="vision_msgs::msg::dds_::ObjectHypothesisWithPose_"
):
    hypothesis: ObjectHypothesis
    pose: PoseWithCovariance


@dataclass
class BoundingBox3D(IdlStruct, typename="vision_msgs::msg::dds_::BoundingBox3D_"):
    center: Pose
    size: Vector3


@dataclass
class Detection3D(IdlStruct, typename="vision_msgs::msg::dds_::Detection3D_"):
    header: Header
    results: sequence[ObjectHypothesisWithPose]
    bbox: BoundingBox3D
    id: str


@dataclass
class Detection3DArray(IdlStruct, typename="vision_msgs::msg::dds_::Detection3DArray_"):
    header: Header
    detections: sequence[Detection3D]


@dataclass
class VisionClass(IdlStruct, typename="vision_msgs::msg::dds_::VisionClass_"):
    class_id: uint16
    class_name: str


@dataclass
class LabelInfo(IdlStruct, typename="vision_msgs::msg::dds_::LabelInfo_"):
    header: Header
    class_map: sequence[VisionClass]
    threshold: float32


def stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def set_stamp(header, ns):
    header.stamp.sec = ns // 1_000_000_000
    header.stamp.nanosec = ns % 1_000_000_000


def decode_detections(msg):
    out = []
    for d in msg.detections:
        q = d.bbox.center.orientation
        out.append(
            {
                "class": d.results[0].hypothesis.class_id if d.results else None,
                "score": d.results[0].hypothesis.score if d.results else None,
                "centre": [d.bbox.center.position.x, d.bbox.center.position.y, d.bbox.center.position.z],
                "size": [d.bbox.size.x, d.bbox.size.y, d.bbox.size.z],
                "yaw": 2.0 * math.atan2(q.z, q.w),
                "quat_xy": [q.x, q.y],
                "id": d.id,
            }
        )
    return {"stamp_ns": stamp_ns(msg.header), "frame_id": msg.header.frame_id, "boxes": out}


@dataclass
class Point32(IdlStruct, typename="geometry_msgs::msg::dds_::Point32_"):
    x: float32
    y: float32
    z: float32


@dataclass
class Polygon(IdlStruct, typename="geometry_msgs::msg::dds_::Polygon_"):
    points: sequence[Point32]


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]


@dataclass
class ObjectClassification(
    IdlStruct, typename="autoware_perception_msgs::msg::dds_::ObjectClassification_"
):
    label: uint8
    probability: float32


@dataclass
class DetectedObjectKinematics(
    IdlStruct, typename="autoware_perception_msgs::msg::dds_::DetectedObjectKinematics_"
):
    pose_with_covariance: PoseWithCovariance
    has_position_covariance: bool
    orientation_availability: uint8
    twist_with_covariance: TwistWithCovariance
    has_twist: bool
    has_twist_covariance: bool


@dataclass
class Shape(IdlStruct, typename="autoware_perception_msgs::msg::dds_::Shape_"):
    type: uint8
    footprint: Polygon
    dimensions: Vector3


@dataclass
class DetectedObject(IdlStruct, typename="autoware_perception_msgs::msg::dds_::DetectedObject_"):
    existence_probability: float32
    classification: sequence[ObjectClassification]
    kinematics: DetectedObjectKinematics
    shape: Shape


@dataclass
class DetectedObjects(IdlStruct, typename="autoware_perception_msgs::msg::dds_::DetectedObjects_"):
    header: Header
    objects: sequence[DetectedObject]


def decode_objects(msg):
    out = []
    for o in msg.objects:
        pose = o.kinematics.pose_with_covariance.pose
        q = pose.orientation
        out.append({
            "label": int(o.classification[0].label) if o.classification else None,
            "class_probability": o.classification[0].probability if o.classification else None,
            "existence": o.existence_probability,
            "centre": [pose.position.x, pose.position.y, pose.position.z],
            "size": [o.shape.dimensions.x, o.shape.dimensions.y, o.shape.dimensions.z],
            "yaw": 2.0 * math.atan2(q.z, q.w),
            "shape_type": int(o.shape.type),
            "orientation_availability": int(o.kinematics.orientation_availability),
            "has_twist": o.kinematics.has_twist,
        })
    return {"stamp_ns": stamp_ns(msg.header), "frame_id": msg.header.frame_id, "objects": out}


def diag_values(arr, suffix):
    """Key/values of the status whose name ends with `suffix`."""
    for s in arr.status:
        if s.name.endswith(suffix):
            d = {kv.key: kv.value for kv in s.values}
            d["_level"] = int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else int(s.level)
            d["_message"] = s.message
            return d
    return None


class Peer:
    def __init__(self, spec):
        self.spec = spec
        self.ns = spec.get("topic_prefix", "")
        rclpy.init()
        self.node = Node("bevheight_test_peer")
        sensor = QoSProfile(
            reliability=ReliabilityPolicy.RELIABLE
            if spec.get("reliable_publisher", True)
            else ReliabilityPolicy.BEST_EFFORT,
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
        )
        self.image_pub = self.node.create_publisher(Image, self.ns + "image", sensor)
        self.jpeg_pub = self.node.create_publisher(CompressedImage, self.ns + "image/compressed", sensor)
        self.info_pub = self.node.create_publisher(CameraInfo, self.ns + "camera_info", 10)
        self.diag = None
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.markers = []
        if spec.get("markers", False):
            self.node.create_subscription(MarkerArray, self.ns + "markers", self.markers.append, 10)
        node_name = spec.get("node", "/bevheight")
        self.param_client = self.node.create_client(SetParameters, node_name + "/set_parameters")

        # Cyclone DDS side: /tf_static (transient local), detections, label_info.
        self.dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
        xcdr1 = Policy.DataRepresentation(use_cdrv0_representation=True)
        static_qos = Qos(
            Policy.Reliability.Reliable(duration(seconds=1)),
            Policy.Durability.TransientLocal,
            Policy.History.KeepLast(1),
            xcdr1,
        )
        self.tf_static = DataWriter(
            self.dp, Topic(self.dp, "rt/tf_static", TFMessage), qos=static_qos
        )
        self.tf = DataWriter(
            self.dp,
            Topic(self.dp, "rt/tf", TFMessage),
            qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10), xcdr1),
        )
        rel = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(50), xcdr1)
        self.det_reader = DataReader(
            self.dp, Topic(self.dp, "rt/" + self.ns + "detections", Detection3DArray), qos=rel
        )
        self.label_reader = DataReader(
            self.dp,
            Topic(self.dp, "rt/" + self.ns + "label_info", LabelInfo),
            qos=Qos(
                Policy.Reliability.Reliable(duration(seconds=1)),
                Policy.Durability.TransientLocal,
                Policy.History.KeepLast(1),
                xcdr1,
            ),
        )
        # /tf_static as a late-joining listener reads it; the peer's own transforms carry stamp 0,
        # the node's the time it published them.
        self.tf_static_reader = DataReader(
            self.dp,
            Topic(self.dp, "rt/tf_static", TFMessage),
            qos=Qos(
                Policy.Reliability.Reliable(duration(seconds=1)),
                Policy.Durability.TransientLocal,
                Policy.History.KeepLast(20),
                xcdr1,
            ),
        )
        self.node_tf_static = []
        self.detections = []  # (receive time ns, decoded)
        self.labels = None
        with open(spec["image_raw"], "rb") as f:
            rgb = f.read()
        w, h = spec["width"], spec["height"]
        self.image = Image()
        self.image.header.frame_id = spec["camera_frame"]
        self.image.width, self.image.height = w, h
        self.image.encoding = spec.get("encoding", "bgr8")
        self.image.step = w * 3
        if self.image.encoding == "bgr8":
            import numpy as np

            px = np.frombuffer(rgb, dtype=np.uint8).reshape(h, w, 3)[:, :, ::-1]
            self.image.data = px.tobytes()
        else:
            self.image.data = rgb
        self.jpeg = CompressedImage()
        self.jpeg.header.frame_id = spec["camera_frame"]
        self.jpeg.format = "jpeg"
        if spec.get("image_jpeg"):
            with open(spec["image_jpeg"], "rb") as f:
                self.jpeg.data = f.read()
        self.info = CameraInfo()
        self.info.header.frame_id = spec["camera_frame"]
        self.info.width, self.info.height = w, h
        self.info.distortion_model = "plumb_bob"
        self.info.d = [0.0] * 5
        self.info.k = [float(v) for v in spec["k"]]
        self.info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        k = spec["k"]
        self.info.p = [k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0]
        self.last_stamp = 0

    def _on_diag(self, msg):
        self.diag = msg

    def send_tf_static(self, transforms):
        self.tf_static.write(TFMessage(transforms=[self.transform(**t) for t in transforms]))

    def transform(self, parent, child, t, q, stamp_ns=0):
        return TransformStamped(
            header=Header(
                stamp=Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
                frame_id=parent,
            ),
            child_frame_id=child,
            transform=Transform(
                translation=Vector3(x=t[0], y=t[1], z=t[2]),
                rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )

    def next_stamp(self):
        ns = max(time.time_ns(), self.last_stamp + 1000)
        self.last_stamp = ns
        return ns

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while True:
            rclpy.spin_once(self.node, timeout_sec=0.0)
            for m in self.tf_static_reader.take(N=20):
                if isinstance(m, TFMessage):
                    ts = [t for t in m.transforms if t.header.stamp.sec or t.header.stamp.nanosec]
                    if ts or (not m.transforms and self.node_tf_static):
                        self.node_tf_static.append([
                            {"parent": t.header.frame_id, "child": t.child_frame_id,
                             "t": [t.transform.translation.x, t.transform.translation.y,
                                   t.transform.translation.z],
                             "q": [t.transform.rotation.x, t.transform.rotation.y,
                                   t.transform.rotation.z, t.transform.rotation.w]}
                            for t in ts])
            for s in self.det_reader.take(N=100):
                # A writer that went away (the node exited) leaves an InvalidSample.
                if isinstance(s, Detection3DArray):
                    self.detections.append((time.time_ns(), decode_detections(s)))
            if self.labels is None:
                got = [m for m in self.label_reader.take(N=1) if isinstance(m, LabelInfo)]
                if got:
                    self.labels = {
                        "classes": [c.class_name for c in got[0].class_map],
                        "ids": [int(c.class_id) for c in got[0].class_map],
                        "threshold": float(got[0].threshold),
                    }
            left = end - time.monotonic()
            if left <= 0:
                return
            time.sleep(min(0.005, left))

    def publish_info(self):
        set_stamp(self.info.header, time.time_ns())
        self.info_pub.publish(self.info)

    def publish_raw(self):
        ns = self.next_stamp()
        set_stamp(self.image.header, ns)
        self.image_pub.publish(self.image)
        return ns

    def publish_jpeg(self):
        ns = self.next_stamp()
        set_stamp(self.jpeg.header, ns)
        self.jpeg_pub.publish(self.jpeg)
        return ns

    def detection_for(self, stamp):
        for _, d in self.detections:
            if d["stamp_ns"] == stamp:
                return d
        return None

    def until_detected(self, publish, timeout, period=0.4):
        """Publishes (with CameraInfo) until a detection for one of the stamps arrives."""
        end = time.monotonic() + timeout
        stamps = []
        while time.monotonic() < end:
            self.publish_info()
            stamps.append(publish())
            t_end = time.monotonic() + period
            while time.monotonic() < t_end:
                self.spin(0.02)
                for s in stamps:
                    d = self.detection_for(s)
                    if d is not None:
                        return s, d
        return None, None

    def set_params(self, pairs, timeout=5.0):
        if not self.param_client.wait_for_service(timeout_sec=timeout):
            return [{"error": "set_parameters service not found"}]
        req = SetParameters.Request()
        for name, value in pairs:
            pv = ParameterValue()
            if isinstance(value, bool):
                pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, value
            elif isinstance(value, float):
                pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, value
            elif isinstance(value, int):
                pv.type, pv.integer_value = ParameterType.PARAMETER_INTEGER, value
            else:
                pv.type, pv.string_value = ParameterType.PARAMETER_STRING, str(value)
            req.parameters.append(Parameter(name=name, value=pv))
        fut = self.param_client.call_async(req)
        end = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < end:
            self.spin(0.01)
        if not fut.done():
            return [{"error": "no reply"}]
        return [{"successful": r.successful, "reason": r.reason} for r in fut.result().results]

    def wait_diag(self, pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.spin(0.05)
            if self.diag is not None:
                v = diag_values(self.diag, self.spec.get("diag_suffix", ": camera"))
                if v is not None and pred(v):
                    return v
        return diag_values(self.diag, self.spec.get("diag_suffix", ": camera")) if self.diag else None

    def all_diag(self):
        if self.diag is None:
            return None
        return {s.name: {kv.key: kv.value for kv in s.values} for s in self.diag.status}


def scenario_detect(p, spec):
    out = {}
    stamp, det = p.until_detected(p.publish_raw, spec.get("timeout_s", 20))
    out["raw"] = {"stamp_ns": stamp, "detection": det}
    stamp, det = p.until_detected(p.publish_jpeg, spec.get("timeout_s", 20))
    out["jpeg"] = {"stamp_ns": stamp, "detection": det}
    p.spin(1.5)
    # Markers go out with each frame's detections: a MarkerArray subscription that matched
    # after those two frames (the model answers faster than discovery) sees the next ones.
    end = time.monotonic() + spec.get("timeout_s", 20)
    while spec.get("markers", False) and not p.markers and time.monotonic() < end:
        p.publish_info()
        p.publish_jpeg()
        p.spin(0.3)
    out["labels"] = p.labels
    out["node_tf_static"] = p.node_tf_static
    out["markers"] = [
        {"n": len(m.markers), "first_action": m.markers[0].action if m.markers else None,
         "frame_id": m.markers[0].header.frame_id if m.markers else None,
         "types": sorted({mk.type for mk in m.markers[1:]})}
        for m in p.markers[:3]
    ]
    out["diagnostics"] = p.all_diag()
    return out


def generation(v):
    return int(v.get("calibration_generation", "0"))


def scenario_params(p, spec):
    out = {}
    stamp, det = p.until_detected(p.publish_raw, spec.get("timeout_s", 20))
    out["first"] = {"stamp_ns": stamp, "ok": det is not None}
    v = p.wait_diag(lambda v: v.get("last_output_stamp_ns") == str(stamp), 5)
    g0 = generation(v) if v else None
    out["generation_before"] = g0
    out["valid"] = p.set_params([("camera.pose.pitch", spec["new_pitch"])])
    v = p.wait_diag(lambda v: generation(v) > (g0 or 0), 5)
    out["generation_after"] = generation(v) if v else None
    stamp, det = p.until_detected(p.publish_raw, spec.get("timeout_s", 20))
    v = p.wait_diag(lambda v: v.get("last_output_stamp_ns") == str(stamp), 5)
    out["second"] = {"stamp_ns": stamp, "detection": det,
                     "generation": int(v["last_output_generation"]) if v and "last_output_generation" in v else None}
    out["invalid"] = {
        "pitch_out_of_range": p.set_params([("camera.pose.pitch", 170.0)]),
        "below_plane": p.set_params([("camera.pose.z", -2.0)]),
        "wrong_type": p.set_params([("camera.pose.pitch", "steep")]),
        "fixed": p.set_params([("score_threshold", 0.9)]),
    }
    v = p.wait_diag(lambda v: True, 2)
    out["generation_end"] = generation(v) if v else None
    out["diagnostics"] = v
    return out


def scenario_stream(p, spec):
    """Images at `image_hz`, pitch sets at `param_hz`, for `seconds`."""
    image_dt = 1.0 / spec["image_hz"]
    param_dt = 1.0 / spec["param_hz"] if spec["param_hz"] > 0 else None
    stamp, det = p.until_detected(p.publish_raw, spec.get("timeout_s", 20))
    first = stamp
    before = p.wait_diag(lambda v: v.get("last_output_stamp_ns") == str(stamp), 5)
    pitches = spec["pitches"]
    p.param_client.wait_for_service(timeout_sec=5)
    sent, param_futs, k = [], [], 0
    t0 = time.monotonic()
    next_img, next_par = t0, t0
    while time.monotonic() - t0 < spec["seconds"]:
        now = time.monotonic()
        if now >= next_img:
            if spec.get("with_info", True):
                p.publish_info()
            sent.append(p.publish_raw() if spec.get("kind", "raw") == "raw" else p.publish_jpeg())
            next_img += image_dt
        if param_dt is not None and now >= next_par:
            req = SetParameters.Request()
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=pitches[k % len(pitches)])
            req.parameters.append(Parameter(name="camera.pose.pitch", value=pv))
            param_futs.append(p.param_client.call_async(req))
            k += 1
            next_par += param_dt
        p.spin(0.002)
    p.spin(2.0)
    end = time.monotonic() + 15.0
    while time.monotonic() < end and not all(f.done() for f in param_futs):
        p.spin(0.05)
    v = p.wait_diag(lambda v: True, 1.5)
    results = [f.result().results[0].successful for f in param_futs if f.done()]
    dets = [(t, d) for t, d in p.detections if d["stamp_ns"] in set(sent)]
    return {
        "first_stamp": first,
        "sent": sent,
        "received": [{"stamp_ns": d["stamp_ns"], "recv_ns": t, "n": len(d["boxes"])} for t, d in dets],
        "param_sets": len(param_futs),
        "param_ok": sum(1 for r in results if r),
        "param_answered": len(results),
        "before": before,
        "diagnostics": v,
    }


def scenario_malformed(p, spec):
    stamp, det = p.until_detected(p.publish_raw, spec.get("timeout_s", 20))
    out = {"first": det is not None}
    good = p.image

    def counted(cause):
        # Frames are decoded when inference takes them (a newer frame replaces an undecoded
        # one), so wait until this one was taken and refused before sending the next.
        key = "malformed." + cause
        p.wait_diag(lambda v: int(v.get(key, "0")) >= 1, 15)

    def raw(cause, **kw):
        m = Image()
        m.header.frame_id = good.header.frame_id
        set_stamp(m.header, p.next_stamp())
        m.width, m.height, m.encoding, m.step = good.width, good.height, good.encoding, good.step
        m.data = kw.pop("data", bytes(16))
        for k, v in kw.items():
            setattr(m, k, v)
        p.image_pub.publish(m)
        counted(cause)

    raw("step_too_small", encoding="bgr8", width=4, height=2, step=6, data=bytes(24))
    raw("unknown_encoding", encoding="yuv422_yuy2", width=4, height=2, step=8, data=bytes(16))
    raw("data_too_short", encoding="bgr8", width=1920, height=1080, step=5760, data=bytes(1000))
    raw("zero_size", encoding="rgb8", width=0, height=0, step=0, data=b"")
    m = CompressedImage()
    m.header.frame_id = good.header.frame_id
    for cause, fmt, data in [
        ("truncated_compressed", "jpeg", p.jpeg.data[: len(p.jpeg.data) // 3]),
        ("corrupt_compressed", "jpeg", b"\x00" * 64),
        ("unsupported_format", "tiff", b"II*\x00" + b"\x00" * 60),
        ("format_mismatch", "png", p.jpeg.data),
        ("empty_data", "jpeg", b""),
    ]:
        set_stamp(m.header, p.next_stamp())
        m.format, m.data = fmt, data
        p.jpeg_pub.publish(m)
        counted(cause)
    info = CameraInfo()
    info.header.frame_id = good.header.frame_id
    info.width, info.height = good.width, good.height
    info.k = [0.0] * 9  # zero K (uncalibrated)
    p.info_pub.publish(info)
    p.spin(0.15)
    info.k = [float("nan")] + [0.0] * 8  # NaN K
    p.info_pub.publish(info)
    p.spin(0.15)
    cam = spec["camera_frame"]
    bad_tf = [
        dict(parent="road", child="bad_nan", t=[0.0, 0.0, 1.0], q=[float("nan"), 0.0, 0.0, 1.0]),
        dict(parent="road", child="bad_norm", t=[0.0, 0.0, 1.0], q=[0.0, 0.0, 0.0, 3.0]),
        dict(parent="", child="bad_empty", t=[0.0, 0.0, 1.0], q=[0.0, 0.0, 0.0, 1.0]),
        dict(parent="selfie", child="selfie", t=[0.0, 0.0, 1.0], q=[0.0, 0.0, 0.0, 1.0]),
    ]
    p.tf.write(TFMessage(transforms=[p.transform(stamp_ns=time.time_ns(), **t) for t in bad_tf]))
    p.spin(0.2)
    out["params"] = {
        "pitch_nan": p.set_params([("camera.pose.pitch", float("nan"))]),
        "pitch_range": p.set_params([("camera.pose.pitch", 120.0)]),
    }
    stamp, det = p.until_detected(p.publish_raw, spec.get("timeout_s", 20))
    out["after"] = det is not None
    p.spin(1.5)
    out["diagnostics"] = p.all_diag()
    return out


def scenario_transport(p, spec):
    """The node subscribes only to `image/compressed`: raw frames go unanswered and the node
    says which stream it takes; JPEG frames are answered."""
    out = {
        "subscribers": {
            "image": p.node.count_subscribers(p.ns + "image"),
            "image/compressed": p.node.count_subscribers(p.ns + "image/compressed"),
        }
    }
    raw = []
    end = time.monotonic() + spec.get("raw_seconds", 3.0)
    while time.monotonic() < end:
        p.publish_info()
        raw.append(p.publish_raw())
        p.spin(0.2)
    v = p.wait_diag(lambda v: any(k.startswith("unsubscribed_publishers.") for k in v), 5)
    out["raw_answered"] = sum(1 for s in raw if p.detection_for(s) is not None)
    out["while_raw"] = v
    stamp, det = p.until_detected(p.publish_jpeg, spec.get("timeout_s", 20))
    out["jpeg_answered"] = det is not None
    # Re-counted after the node's discovery has settled.
    out["subscribers_end"] = {
        "image": p.node.count_subscribers(p.ns + "image"),
        "image/compressed": p.node.count_subscribers(p.ns + "image/compressed"),
    }
    return out


def scenario_faults(p, spec):
    """Frames (`kind`: "raw" or "jpeg") at `image_hz` for up to `seconds`, every camera status
    kept; with `until_message`, stops once a status message contains it (then keeps listening
    `after_s`)."""
    statuses = []
    seen = None

    def on_diag(msg):
        v = diag_values(msg, spec.get("diag_suffix", ": camera"))
        if v is not None:
            statuses.append({"level": v["_level"], "message": v["_message"],
                             "detector_errors": v.get("detector_errors"),
                             "frames_processed": v.get("frames_processed"),
                             "dropped.detector_error": v.get("dropped.detector_error")})

    p.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    publish = p.publish_jpeg if spec.get("kind", "raw") == "jpeg" else p.publish_raw
    stamps = []
    end = time.monotonic() + spec["seconds"]
    dt = 1.0 / spec["image_hz"]
    while time.monotonic() < end:
        p.publish_info()
        stamps.append(publish())
        p.spin(dt)
        if seen is None and spec.get("until_message"):
            if any(spec["until_message"] in s["message"] for s in statuses):
                seen = time.monotonic()
                end = min(end, seen + spec.get("after_s", 1.0))
    return {"sent": len(stamps),
            "answered": sum(1 for s in stamps if p.detection_for(s) is not None),
            "statuses": statuses}


def scenario_stop_continue(p, spec):
    """Detects a JPEG frame, then `cycles` times stops the node (SIGSTOP) for `stopped_s`,
    continues it (SIGCONT) and waits for a detection of a new frame: every DDS thread of the
    node survives the EINTR a stop and continue leaves (signal(7)). The node's pid is read from
    `pid_file`, which the test writes once the node runs."""
    import signal

    first = p.until_detected(p.publish_jpeg, spec.get("timeout_s", 30))[1] is not None
    end = time.monotonic() + 30
    while not os.path.exists(spec["pid_file"]) and time.monotonic() < end:
        time.sleep(0.05)
    with open(spec["pid_file"]) as f:
        pid = int(f.read())
    after = []
    for _ in range(spec.get("cycles", 3)):
        os.kill(pid, signal.SIGSTOP)
        time.sleep(spec.get("stopped_s", 1.0))
        os.kill(pid, signal.SIGCONT)
        p.spin(0.3)
        stamp, det = p.until_detected(p.publish_jpeg, spec.get("timeout_s", 30))
        after.append(det is not None)
    return {"first": first, "after_continue": after}


def scenario_rosout(p, spec):
    """/rosout as `ros2 topic echo /rosout` sees it: the node's records while it detects a frame
    and refuses a pose."""
    from rcl_interfaces.msg import Log

    logs = []
    q = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                   history=HistoryPolicy.KEEP_LAST, depth=1000)
    p.node.create_subscription(
        Log, "/rosout",
        lambda m: logs.append({"name": m.name, "level": int.from_bytes(m.level, "little")
                               if isinstance(m.level, bytes) else int(m.level),
                               "msg": m.msg, "function": m.function, "line": m.line,
                               "stamp_ns": m.stamp.sec * 10**9 + m.stamp.nanosec}), q)
    stamp, det = p.until_detected(p.publish_raw, spec.get("timeout_s", 20))
    refused = p.set_params([("camera.pose.pitch", 170.0)])
    p.spin(1.5)
    return {"detected": det is not None, "refused": refused,
            "logs": [l for l in logs if "bevheight" in l["name"]]}


def scenario_tf_out(p, spec):
    """The node's own camera pose on /tf_static: after the first detection, then after a pitch
    set (republished)."""
    stamp, det = p.until_detected(p.publish_raw, spec.get("timeout_s", 20))
    p.spin(1.0)
    first = list(p.node_tf_static)
    valid = p.set_params([("camera.pose.pitch", spec["new_pitch"])])
    end = time.monotonic() + 5
    while time.monotonic() < end and len(p.node_tf_static) <= len(first):
        p.spin(0.1)
    p.spin(0.5)
    v = p.wait_diag(lambda v: v.get("extrinsics_source") == "parameters", 5)
    return {"detected": det is not None, "first": first, "valid": valid,
            "all": p.node_tf_static, "camera": v, "shared": p.all_diag()}


def scenario_param_info(p, spec):
    """rclpy's AsyncParameterClient against the node: descriptors, and camera.pose.* reading the
    pose in effect as it comes from TF, then from a set."""
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(p.node, spec.get("node", "/bevheight"))
    out = {"services": client.wait_for_services(timeout_sec=10.0)}

    def wait(fut, timeout=5.0):
        end = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < end:
            p.spin(0.01)
        return fut.result() if fut.done() else None

    def pose():
        names = ["camera.pose." + n for n in ("x", "y", "z", "roll", "pitch", "yaw")]
        r = wait(client.get_parameters(names))
        return {n.split(".")[-1]: (v.type, v.double_value) for n, v in zip(names, r.values)} if r else None

    stamp, det = p.until_detected(p.publish_raw, spec.get("timeout_s", 20))
    out["detected"] = det is not None
    p.spin(0.5)
    out["pose_from_tf"] = pose()
    names = spec["describe"]
    r = wait(client.describe_parameters(names))
    out["described"] = {
        n: {"type": d.type, "description": d.description, "read_only": d.read_only,
            "constraints": d.additional_constraints,
            "fp_range": [[x.from_value, x.to_value] for x in d.floating_point_range]}
        for n, d in zip(names, r.descriptors)
    } if r else None
    lst = wait(client.list_parameters([], 0))
    out["listed"] = sorted(lst.result.names) if lst else None
    # TF moves the camera: the pose parameters follow.
    p.send_tf_static(spec["tf_static_2"])
    end = time.monotonic() + 5
    moved = None
    while time.monotonic() < end:
        p.publish_info()
        p.publish_raw()
        p.spin(0.3)
        moved = pose()
        if moved and abs(moved["pitch"][1] - out["pose_from_tf"]["pitch"][1]) > 1.0:
            break
    out["pose_after_tf"] = moved
    r = wait(client.set_parameters([rclpy.parameter.Parameter("camera.pose.pitch", value=spec["new_pitch"])]))
    out["set"] = [{"successful": x.successful, "reason": x.reason} for x in r.results] if r else None
    p.spin(0.5)
    out["pose_after_set"] = pose()
    r = wait(client.set_parameters([rclpy.parameter.Parameter("score_threshold", value=0.9)]))
    out["set_read_only"] = [{"successful": x.successful, "reason": x.reason} for x in r.results] if r else None
    return out


def scenario_autoware(p, spec):
    """`output_format: autoware`: the boxes of a raw frame as DetectedObjects on `objects`."""
    rel = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(50),
              Policy.DataRepresentation(use_cdrv0_representation=True))
    reader = DataReader(p.dp, Topic(p.dp, "rt/" + p.ns + "objects", DetectedObjects), qos=rel)
    got = []
    end = time.monotonic() + spec.get("timeout_s", 20)
    stamps = []
    while time.monotonic() < end:
        p.publish_info()
        stamps.append(p.publish_raw())
        t_end = time.monotonic() + 0.4
        while time.monotonic() < t_end:
            p.spin(0.02)
            got += [decode_objects(m) for m in reader.take(N=10) if isinstance(m, DetectedObjects)]
        match = [g for g in got if g["stamp_ns"] in stamps]
        if match:
            p.spin(1.0)
            return {"objects": match[0], "detections_received": len(p.detections)}
    return {"objects": None, "detections_received": len(p.detections)}


def scenario_soak(p, spec):
    """A long stream for `bevheight bench soak`: images at `image_hz`, pitch sets at `param_hz`
    for `seconds`; one JSON line per `window_s` (frames sent, detections matched by stamp with
    their latency, pose sets answered, the node's diagnostics), then the final line."""
    image_dt = 1.0 / spec["image_hz"]
    param_dt = 1.0 / spec["param_hz"] if spec["param_hz"] > 0 else None
    window_s = spec.get("window_s", 60.0)
    stamp, det = p.until_detected(p.publish_jpeg, spec.get("timeout_s", 60))
    if stamp is None:
        return {"error": "no detection for the first frame"}
    p.wait_diag(lambda v: v.get("last_output_stamp_ns") == str(stamp), 5)
    p.param_client.wait_for_service(timeout_sec=5)
    print(json.dumps({"start": True, "diagnostics": p.wait_diag(lambda v: True, 0.5)}), flush=True)
    pitches = spec["pitches"]
    sent_all = set()
    totals = {"sent": 0, "received": 0, "param_sets": 0, "param_ok": 0, "param_failed": 0}
    window = {"sent": 0, "latencies_ms": [], "param_sets": 0, "param_ok": 0}
    pending, k = [], 0

    def collect():
        for t, d in p.detections:
            if d["stamp_ns"] in sent_all:
                window["latencies_ms"].append((t - d["stamp_ns"]) / 1e6)
                sent_all.discard(d["stamp_ns"])
                totals["received"] += 1
        p.detections.clear()
        still = []
        for f in pending:
            if f.done():
                ok = f.result().results[0].successful
                window["param_ok"] += ok
                totals["param_ok"] += ok
                totals["param_failed"] += not ok
            else:
                still.append(f)
        pending[:] = still

    def flush(index, final=False):
        lat = sorted(window["latencies_ms"])
        q = lambda x: lat[round((len(lat) - 1) * x)] if lat else None
        line = {"window": index, "final": final, "sent": window["sent"], "received": len(lat),
                "latency_p50_ms": q(0.5), "latency_p95_ms": q(0.95),
                "param_sets": window["param_sets"], "param_ok": window["param_ok"],
                "totals": dict(totals),
                "diagnostics": diag_values(p.diag, spec.get("diag_suffix", ": camera")) if p.diag else None}
        print(json.dumps(line), flush=True)
        window.update({"sent": 0, "latencies_ms": [], "param_sets": 0, "param_ok": 0})

    t0 = time.monotonic()
    next_img, next_par, next_flush, index = t0, t0, t0 + window_s, 1
    while time.monotonic() - t0 < spec["seconds"]:
        now = time.monotonic()
        if now >= next_img:
            p.publish_info()
            sent_all.add(p.publish_jpeg())
            window["sent"] += 1
            totals["sent"] += 1
            next_img += image_dt
        if param_dt is not None and now >= next_par:
            req = SetParameters.Request()
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=pitches[k % len(pitches)])
            req.parameters.append(Parameter(name="camera.pose.pitch", value=pv))
            pending.append(p.param_client.call_async(req))
            window["param_sets"] += 1
            totals["param_sets"] += 1
            k += 1
            next_par += param_dt
        if now >= next_flush:
            collect()
            flush(index)
            index += 1
            next_flush += window_s
        p.spin(0.002)
        collect()
    end = time.monotonic() + 5.0
    while time.monotonic() < end and (pending or time.monotonic() < end - 3.0):
        p.spin(0.05)
        collect()
    totals["param_unanswered"] = len(pending)
    flush(index, final=True)
    return {"done": True, "totals": totals}


def main():
    scenario, spec_path = sys.argv[1], sys.argv[2]
    with open(spec_path) as f:
        spec = json.load(f)
    p = Peer(spec)
    p.send_tf_static(spec["tf_static"])
    p.spin(0.3)
    print("READY", flush=True)
    fn = {
        "detect": scenario_detect,
        "params": scenario_params,
        "stream": scenario_stream,
        "malformed": scenario_malformed,
        "transport": scenario_transport,
        "faults": scenario_faults,
        "stop_continue": scenario_stop_continue,
        "rosout": scenario_rosout,
        "tf_out": scenario_tf_out,
        "param_info": scenario_param_info,
        "autoware": scenario_autoware,
        "soak": scenario_soak,
    }[scenario]
    result = fn(p, spec)
    print(json.dumps(result), flush=True)
    p.node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
