"""pdnav recordings as ROS 2 bags (rosbag2, MCAP storage, CDR), written with the pure-Python ``rosbags`` library.

Standard message types (ROS 2 Humble definitions) and the topics they go to:

- ``/pdnav/<camera>/image/compressed``: ``sensor_msgs/msg/CompressedImage`` (the JPEG bytes as on the wire;
  a ``bgr8`` frame is JPEG-encoded once), ``frame_id`` = the camera's optical frame (named after the camera);
- ``/pdnav/<camera>/camera_info``: ``sensor_msgs/msg/CameraInfo`` (K, D, P from the calibration, no
  rectification; ``convert.ros_distortion`` names the distortion model);
- ``/pdnav/people``: ``people_msgs/msg/People`` (the definitions of ROS's ``people_msgs``, ``PEOPLE_MSGS``): a
  Person per track, ``name`` = the track id, position and velocity in ``map``, ``reliability`` 1, the 2x2
  covariance as ``tagnames`` ``cov_xx``, ``cov_xy``, ``cov_yy`` with their ``tags`` values (m^2);
- ``/pdnav/people/markers``: ``visualization_msgs/msg/MarkerArray``: DELETEALL, then per track a person-sized
  cylinder (namespace ``people``), its velocity arrow (``velocity``), 2-sigma covariance ellipse (``covariance``)
  and id text (``ids``), marker id = track id;
- ``/pdnav/plan``: ``nav_msgs/msg/Path`` in ``map``, each pose facing the next waypoint;
- ``/pdnav/robot_pose``: ``geometry_msgs/msg/PoseStamped`` in ``map``;
- ``/tf``: ``tf2_msgs/msg/TFMessage`` ``map`` -> ``base_link`` at every pose; ``/tf_static`` (offered
  transient-local, as ROS 2 latches it): every camera from its calibration under ``map`` (static mount) or
  ``base_link`` (robot mount).

Stamps: every header carries the message's own wire ``stamp`` (capture or computation time); the bag's
timestamp of each message is the time the recorder received it, as ``ros2 bag record`` does.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from pdnav_core.errors import DataNotFoundError, InputError
from pdnav_core.foxglove.convert import (PERSON_DIAMETER_M, PERSON_HEIGHT_M, ROBOT_FRAME, WORLD_FRAME, ellipse,
                                         intrinsic_matrices, jpeg_bytes, quaternion_xyzw, ros_distortion, track_rgb,
                                         yaw_xyzw)
from pdnav_core.geometry.calibration import Calibration
from pdnav_core.recording import RecordingReader
from pdnav_core.schema import CameraInfo, Frame, Keys, Plan, RobotPose, SchemaError, Tracks

PEOPLE_MSGS = {
    "people_msgs/msg/Person": "string name\ngeometry_msgs/Point position\ngeometry_msgs/Point velocity\n"
                              "float64 reliability\nstring[] tagnames\nstring[] tags\n",
    "people_msgs/msg/People": "std_msgs/Header header\npeople_msgs/Person[] people\n",
}
"""The ``people_msgs`` definitions the tracked people are written in (as ROS's people_msgs package declares them)."""
PEOPLE_TOPIC = "/pdnav/people"
MARKERS_TOPIC = "/pdnav/people/markers"
PLAN_TOPIC = "/pdnav/plan"
POSE_TOPIC = "/pdnav/robot_pose"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"


def image_topic(camera: str) -> str:
    return f"/pdnav/{camera}/image/compressed"


def camera_info_topic(camera: str) -> str:
    return f"/pdnav/{camera}/camera_info"


def typestore() -> Any:
    """The ROS 2 Humble typestore with the people_msgs types added."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    for name, text in PEOPLE_MSGS.items():
        store.register(get_types_from_msg(text, name))
    return store


class Ros2Messages:
    """Builds ROS 2 messages of a typestore, every field not given at its zero value."""

    _ZERO = {"string": "", "bool": False}
    _BYTES = ("byte", "char", "octet")

    def __init__(self, store: Any) -> None:
        self.store = store

    def _zero(self, desc: tuple[Any, Any]) -> Any:
        from rosbags.interfaces import Nodetype

        kind, arg = desc
        if kind == Nodetype.BASE:
            return self._ZERO.get(arg[0], 0.0 if arg[0].startswith("float") else 0)
        if kind == Nodetype.NAME:
            return self.make(arg)
        sub, count = arg
        if sub[0] == Nodetype.BASE and sub[1][0] not in self._ZERO:
            dtype = np.uint8 if sub[1][0] in self._BYTES else np.dtype(sub[1][0])
            return np.zeros(count if kind == Nodetype.ARRAY else 0, dtype=dtype)
        return [self._zero(sub) for _ in range(count if kind == Nodetype.ARRAY else 0)]

    def make(self, typename: str, **fields: Any) -> Any:
        """A ``typename`` message with ``fields`` set (a numeric list given for an array field becomes numpy)."""
        _consts, defs = self.store.fielddefs[typename]
        values = {}
        for name, desc in defs:
            if name not in fields:
                values[name] = self._zero(desc)
            else:
                zero = self._zero(desc) if isinstance(fields[name], (list, tuple)) else None
                values[name] = (np.asarray(fields[name], dtype=zero.dtype) if isinstance(zero, np.ndarray)
                                else fields[name])
        return self.store.types[typename](**values)

    # -- common parts
    def time(self, seconds: float) -> Any:
        sec = math.floor(seconds)
        return self.make("builtin_interfaces/msg/Time", sec=int(sec), nanosec=min(int(round((seconds - sec) * 1e9)),
                                                                                  999_999_999))

    def header(self, seconds: float, frame_id: str) -> Any:
        return self.make("std_msgs/msg/Header", stamp=self.time(seconds), frame_id=frame_id)

    def point(self, x: float, y: float, z: float = 0.0) -> Any:
        return self.make("geometry_msgs/msg/Point", x=float(x), y=float(y), z=float(z))

    def quaternion(self, rotation: np.ndarray) -> Any:
        x, y, z, w = quaternion_xyzw(rotation)
        return self.make("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=w)

    def yaw(self, theta: float) -> Any:
        x, y, z, w = yaw_xyzw(theta)
        return self.make("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=w)

    def pose(self, x: float, y: float, z: float = 0.0, theta: float = 0.0) -> Any:
        return self.make("geometry_msgs/msg/Pose", position=self.point(x, y, z), orientation=self.yaw(theta))

    def color(self, r: float, g: float, b: float, a: float = 1.0) -> Any:
        return self.make("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a)

    # -- pdnav messages
    def compressed_image(self, frame: Frame) -> Any:
        return self.make("sensor_msgs/msg/CompressedImage", header=self.header(frame.stamp, frame.camera),
                         format="jpeg", data=np.frombuffer(jpeg_bytes(frame), np.uint8))

    def camera_info(self, camera: str, seconds: float, cal: Calibration) -> Any:
        model, d = ros_distortion(cal.camera.distortion)
        k, p = intrinsic_matrices(cal)
        return self.make("sensor_msgs/msg/CameraInfo", header=self.header(seconds, camera), height=cal.camera.height,
                         width=cal.camera.width, distortion_model=model, d=d, k=k,
                         r=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], p=p)

    def people(self, tracks: Tracks) -> Any:
        persons = [self.make("people_msgs/msg/Person", name=str(t.id), position=self.point(t.x, t.y),
                             velocity=self.point(t.vx, t.vy), reliability=1.0,
                             tagnames=["cov_xx", "cov_xy", "cov_yy"],
                             tags=[repr(float(t.cov[0, 0])), repr(float(t.cov[0, 1])), repr(float(t.cov[1, 1]))])
                   for t in tracks.tracks]
        return self.make("people_msgs/msg/People", header=self.header(tracks.stamp, WORLD_FRAME), people=persons)

    def markers(self, tracks: Tracks) -> Any:
        header = self.header(tracks.stamp, WORLD_FRAME)
        marker = self.store.types["visualization_msgs/msg/Marker"]
        out = [self.make("visualization_msgs/msg/Marker", header=header, action=marker.DELETEALL)]
        for t in tracks.tracks:
            color = self.color(*track_rgb(t.id), 0.8)
            out.append(self.make("visualization_msgs/msg/Marker", header=header, ns="people", id=t.id,
                                 type=marker.CYLINDER, pose=self.pose(t.x, t.y, PERSON_HEIGHT_M / 2),
                                 scale=self.make("geometry_msgs/msg/Vector3", x=PERSON_DIAMETER_M, y=PERSON_DIAMETER_M,
                                                 z=PERSON_HEIGHT_M), color=color))
            out.append(self.make("visualization_msgs/msg/Marker", header=header, ns="velocity", id=t.id,
                                 type=marker.ARROW, pose=self.make("geometry_msgs/msg/Pose", orientation=self.yaw(0.0)),
                                 points=[self.point(t.x, t.y, 1.0), self.point(t.x + t.vx, t.y + t.vy, 1.0)],
                                 scale=self.make("geometry_msgs/msg/Vector3", x=0.05, y=0.15, z=0.15), color=color))
            out.append(self.make("visualization_msgs/msg/Marker", header=header, ns="covariance", id=t.id,
                                 type=marker.LINE_STRIP, pose=self.make("geometry_msgs/msg/Pose",
                                                                        orientation=self.yaw(0.0)),
                                 points=[self.point(x, y, 0.02) for x, y in ellipse(t.x, t.y, t.cov, closed=True)],
                                 scale=self.make("geometry_msgs/msg/Vector3", x=0.03), color=color))
            out.append(self.make("visualization_msgs/msg/Marker", header=header, ns="ids", id=t.id,
                                 type=marker.TEXT_VIEW_FACING, pose=self.pose(t.x, t.y, PERSON_HEIGHT_M + 0.3),
                                 scale=self.make("geometry_msgs/msg/Vector3", z=0.3), color=self.color(1, 1, 1),
                                 text=str(t.id)))
        return self.make("visualization_msgs/msg/MarkerArray", markers=out)

    def path(self, plan: Plan) -> Any:
        pts = plan.waypoints
        heads = [math.atan2(b[1] - a[1], b[0] - a[0]) for a, b in zip(pts[:-1], pts[1:])]
        heads += heads[-1:] or [0.0]
        poses = [self.make("geometry_msgs/msg/PoseStamped", header=self.header(plan.stamp, WORLD_FRAME),
                           pose=self.pose(x, y, 0.0, th)) for (x, y), th in zip(pts.tolist(), heads)]
        return self.make("nav_msgs/msg/Path", header=self.header(plan.stamp, WORLD_FRAME), poses=poses)

    def pose_stamped(self, pose: RobotPose) -> Any:
        return self.make("geometry_msgs/msg/PoseStamped", header=self.header(pose.stamp, WORLD_FRAME),
                         pose=self.pose(pose.x, pose.y, 0.0, pose.theta))

    def transform(self, seconds: float, parent: str, child: str, translation: Any, rotation: Any) -> Any:
        tx, ty, tz = (float(v) for v in translation)
        return self.make("geometry_msgs/msg/TransformStamped", header=self.header(seconds, parent),
                         child_frame_id=child, transform=self.make(
                             "geometry_msgs/msg/Transform",
                             translation=self.make("geometry_msgs/msg/Vector3", x=tx, y=ty, z=tz), rotation=rotation))

    def robot_tf(self, pose: RobotPose) -> Any:
        return self.make("tf2_msgs/msg/TFMessage", transforms=[
            self.transform(pose.stamp, WORLD_FRAME, ROBOT_FRAME, (pose.x, pose.y, 0.0), self.yaw(pose.theta))])

    def camera_tf(self, seconds: float, calibrations: Mapping[str, Calibration]) -> Any:
        return self.make("tf2_msgs/msg/TFMessage", transforms=[
            self.transform(seconds, WORLD_FRAME if cal.mount == "static" else ROBOT_FRAME, name, cal.pose.translation,
                           self.quaternion(cal.pose.rotation)) for name, cal in sorted(calibrations.items())])


# ------------------------------------------------------------------------------------------------ export
def export_ros2(source: str | Path, out: str | Path,
                calibrations: Mapping[str, Calibration] | None = None) -> dict[str, int]:
    """Write pdnav recording ``source`` as the ROS 2 bag folder ``out`` (which must not exist); returns the
    messages written per topic. ``calibrations`` (a calibration file's) win over the recording's ``cam/*/info``.
    The source is read through once first, so a damaged one fails (RecordingError) before anything is written."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

    reader = RecordingReader(source)
    info = reader.check()
    prefix, _, site = (info.root or "pdnav/default").partition("/")
    keys = Keys(site=site, prefix=prefix)
    out = Path(out)
    if out.exists():
        raise InputError(f"ROS 2 bag folder {out} exists already (not overwritten)")
    if not out.parent.is_dir():
        raise DataNotFoundError(f"cannot write the ROS 2 bag {out}: {out.parent} is not a folder")
    store = typestore()
    ros = Ros2Messages(store)
    fixed = dict(calibrations or {})
    cams: dict[str, Calibration] = dict(fixed)
    latched = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, QosTime(0, 0),
                  QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
    counts: dict[str, int] = {}
    try:
        with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            connections: dict[str, Any] = {}

            def write(topic: str, msg: Any, t: float) -> None:
                conn = connections.get(topic)
                if conn is None:
                    qos = (latched,) if topic == TF_STATIC_TOPIC else ()
                    conn = connections[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=store,
                                                                      offered_qos_profiles=qos)
                writer.write(conn, int(t * 1e9), store.serialize_cdr(msg, msg.__msgtype__))
                counts[topic] = counts.get(topic, 0) + 1

            if fixed:
                write(TF_STATIC_TOPIC, ros.camera_tf(info.start or 0.0, fixed), info.start or 0.0)
            for sample in reader.samples():
                for topic, msg in _convert(ros, keys, sample.key, sample.payload, cams, fixed):
                    write(topic, msg, sample.time)
    except WriterError as exc:
        raise InputError(f"cannot write the ROS 2 bag {out}: {exc}") from None
    return counts


def _convert(ros: Ros2Messages, keys: Keys, key: str, payload: bytes, cams: dict[str, Calibration],
             fixed: Mapping[str, Calibration]) -> list[tuple[str, Any]]:
    """The ROS 2 (topic, message) pairs of one recorded sample (``cams`` keeps the cameras' calibrations)."""
    rel = key[len(keys.root) + 1:].split("/") if key.startswith(keys.root + "/") else []
    if len(rel) == 3 and rel[0] == "cam" and rel[2] == "frame":
        frame = Frame.decode(payload)
        return [(image_topic(frame.camera), ros.compressed_image(frame))]
    if len(rel) == 3 and rel[0] == "cam" and rel[2] == "info":
        msg = CameraInfo.decode(payload)
        cal = fixed.get(msg.camera) or msg.calibration()
        out = [(camera_info_topic(msg.camera), ros.camera_info(msg.camera, msg.stamp, cal))]
        known = cams.get(msg.camera)
        if msg.camera not in fixed and (known is None or known.to_dict() != cal.to_dict()):
            cams[msg.camera] = cal
            out.append((TF_STATIC_TOPIC, ros.camera_tf(msg.stamp, {msg.camera: cal})))
        return out
    if rel == ["tracks"]:
        tracks = Tracks.decode(payload)
        return [(PEOPLE_TOPIC, ros.people(tracks)), (MARKERS_TOPIC, ros.markers(tracks))]
    if rel == ["robot", "plan"]:
        return [(PLAN_TOPIC, ros.path(Plan.decode(payload)))]
    if rel == ["robot", "pose"]:
        pose = RobotPose.decode(payload)
        return [(POSE_TOPIC, ros.pose_stamped(pose)), (TF_TOPIC, ros.robot_tf(pose))]
    if not rel:
        raise SchemaError(f"recorded key {key!r} is not under {keys.root}")
    return []  # proposals, detections (drawn as people), goal (in the plan), stats: no standard ROS 2 type
