#!/usr/bin/env python3
"""Bag fixtures and digests made by real ROS tooling (rosbags + mcap), for the Rust bag tests.

Needs: pip install rosbags mcap

Subcommands (all print JSON on stdout):

  write OUT --msg-dir DIR
      Writes rosbag2 bags with rosbags (MCAP, MCAP with zstd storage compression, sqlite3, and
      both with rosbag2's file- and message-mode zstd compression) and
      re-chunks the MCAP with the `mcap` package (lz4 with summary, zstd without summary/index).
      vision_msgs (not in rosbags' Jazzy store) are registered from our msg/ folder with
      rosbags.typesys.get_types_from_msg. Writes OUT/expected.json: every message written, as
      plain JSON, in write order.

  digest BAG
      Reads BAG (directory or file) with rosbags, registering each type *from the definition
      stored in the bag* into an empty type store, and with the `mcap` package for .mcap files.
      Prints every message (topic, type, timestamp, fields, CDR bytes as hex) and, per topic,
      the stored type hash and the one rosbags computes from the stored definition.

  types --msg-dir DIR
      Registers every .msg in DIR and prints, per type, rosbags' RIHS01 hash and, where
      rosbags' Jazzy store has the type, the Jazzy store's hash.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

BASE_NS = 1_700_000_000_000_000_000


def msg_types_from_dir(msg_dir: Path) -> dict:
    """All definitions in msg/<pkg>/<Name>.msg, parsed by rosbags."""
    types: dict = {}
    for f in sorted(msg_dir.glob('*/*.msg')):
        name = f'{f.parent.name}/msg/{f.stem}'
        types.update(get_types_from_msg(f.read_text(), name))
    return types


def jazzy_plus_ours(msg_dir: Path):
    """rosbags' Jazzy store plus the types of msg/ it lacks (vision_msgs)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    ours = msg_types_from_dir(msg_dir)
    store.register({k: v for k, v in ours.items() if k not in store.fielddefs})
    return store


def plain(x):
    """A rosbags message as JSON-able data."""
    if dataclasses.is_dataclass(x):
        return {f.name: plain(getattr(x, f.name)) for f in dataclasses.fields(x)
                if f.name != '__msgtype__' and not f.name.isupper()}  # constants are upper case
    if isinstance(x, np.ndarray):
        return [plain(v) for v in x.tolist()]
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, (bytes, bytearray, memoryview)):
        return list(bytes(x))
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    return x


def build_messages(ts):
    """Deterministic messages of every type the node speaks: (topic, type, time_ns, msg)."""
    T = ts.types
    Time = T['builtin_interfaces/msg/Time']
    Duration = T['builtin_interfaces/msg/Duration']
    Header = T['std_msgs/msg/Header']
    Point = T['geometry_msgs/msg/Point']
    Vector3 = T['geometry_msgs/msg/Vector3']
    Quaternion = T['geometry_msgs/msg/Quaternion']
    Pose = T['geometry_msgs/msg/Pose']

    def header(i: int, frame: str):
        return Header(stamp=Time(sec=1_700_000_000 + i, nanosec=1000 * i + 7), frame_id=frame)

    out = []
    for i in range(3):
        t = BASE_NS + i * 100_000_000
        h, w = 3, 4
        data = np.array([(k * 7 + 3 * i) % 256 for k in range(h * w * 3)], dtype=np.uint8)
        out.append(('/camera/image', 'sensor_msgs/msg/Image', t, T['sensor_msgs/msg/Image'](
            header=header(i, 'camera_optical'), height=h, width=w, encoding='bgr8',
            is_bigendian=0, step=w * 3, data=data)))
        out.append(('/camera/image/compressed', 'sensor_msgs/msg/CompressedImage', t + 1,
                    T['sensor_msgs/msg/CompressedImage'](
                        header=header(i, 'camera_optical'), format='jpeg',
                        data=np.frombuffer(bytes([0xFF, 0xD8, 0xFF, 0xE0, i, 0xFF, 0xD9]),
                                           dtype=np.uint8))))
        out.append(('/camera/camera_info', 'sensor_msgs/msg/CameraInfo', t + 2,
                    T['sensor_msgs/msg/CameraInfo'](
                        header=header(i, 'camera_optical'), height=1080, width=1920,
                        distortion_model='plumb_bob',
                        d=np.array([-0.25, 0.125, 0.001, -0.002, 0.0 + i]),
                        k=np.array([2183.375, 0.0, 940.59, 0.0, 2329.297, 567.568, 0.0, 0.0, 1.0]),
                        r=np.array([1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]),
                        p=np.array([2183.375, 0, 940.59, 0, 0, 2329.297, 567.568, 0, 0, 0, 1, 0],
                                   dtype=np.float64),
                        binning_x=0, binning_y=0,
                        roi=T['sensor_msgs/msg/RegionOfInterest'](
                            x_offset=1, y_offset=2, height=3, width=4, do_rectify=True))))
    TS = T['geometry_msgs/msg/TransformStamped']
    Tr = T['geometry_msgs/msg/Transform']
    out.append(('/tf_static', 'tf2_msgs/msg/TFMessage', BASE_NS + 5, T['tf2_msgs/msg/TFMessage'](
        transforms=[
            TS(header=header(0, 'world'), child_frame_id='virtual_lidar',
               transform=Tr(translation=Vector3(x=1.5, y=-2.25, z=0.0),
                            rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))),
            TS(header=header(0, 'virtual_lidar'), child_frame_id='camera_optical',
               transform=Tr(translation=Vector3(x=0.0, y=0.0, z=6.5),
                            rotation=Quaternion(x=-0.5, y=0.5, z=-0.5, w=0.5))),
        ])))
    OH = T['vision_msgs/msg/ObjectHypothesis']
    OHP = T['vision_msgs/msg/ObjectHypothesisWithPose']
    PWC = T['geometry_msgs/msg/PoseWithCovariance']
    BB = T['vision_msgs/msg/BoundingBox3D']
    D3 = T['vision_msgs/msg/Detection3D']
    for i in range(2):
        t = BASE_NS + i * 100_000_000 + 50_000_000
        dets = []
        for j, cls in enumerate(['Car', 'Pedestrian'][: i + 1]):
            pose = Pose(position=Point(x=10.0 + j, y=-3.5 * j, z=0.75),
                        orientation=Quaternion(x=0.0, y=0.0, z=0.38268343236508984,
                                               w=0.9238795325112867))
            dets.append(D3(
                header=header(i, 'virtual_lidar'),
                results=[OHP(hypothesis=OH(class_id=cls, score=0.875 - 0.125 * j),
                             pose=PWC(pose=pose,
                                      covariance=np.array([0.01 * k for k in range(36)])))],
                bbox=BB(center=pose, size=Vector3(x=4.5, y=1.8, z=1.5)),
                id=f'det-{i}-{j}'))
        out.append(('/detections', 'vision_msgs/msg/Detection3DArray', t,
                    T['vision_msgs/msg/Detection3DArray'](header=header(i, 'virtual_lidar'),
                                                          detections=dets)))
    VC = T['vision_msgs/msg/VisionClass']
    out.append(('/label_info', 'vision_msgs/msg/LabelInfo', BASE_NS + 6,
                T['vision_msgs/msg/LabelInfo'](
                    header=header(0, ''),
                    class_map=[VC(class_id=0, class_name='Car'), VC(class_id=1, class_name='Cyclist'),
                               VC(class_id=65535, class_name='Pedestrian')],
                    threshold=0.45)))
    Color = T['std_msgs/msg/ColorRGBA']
    Marker = T['visualization_msgs/msg/Marker']
    out.append(('/markers', 'visualization_msgs/msg/MarkerArray', BASE_NS + 60_000_000,
                T['visualization_msgs/msg/MarkerArray'](markers=[Marker(
                    header=header(0, 'virtual_lidar'), ns='boxes', id=3, type=1, action=0,
                    pose=Pose(position=Point(x=1.0, y=2.0, z=3.0),
                              orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                    scale=Vector3(x=4.5, y=1.8, z=1.5),
                    color=Color(r=1.0, g=0.5, b=0.25, a=0.75),
                    lifetime=Duration(sec=0, nanosec=200_000_000), frame_locked=False,
                    points=[Point(x=0.0, y=0.0, z=0.0), Point(x=1.0, y=1.0, z=1.0)],
                    colors=[Color(r=0.0, g=1.0, b=0.0, a=1.0)],
                    texture_resource='',
                    texture=T['sensor_msgs/msg/CompressedImage'](
                        header=header(0, ''), format='', data=np.array([], dtype=np.uint8)),
                    uv_coordinates=[T['visualization_msgs/msg/UVCoordinate'](u=0.5, v=0.25)],
                    text='Car 0.88', mesh_resource='',
                    mesh_file=T['visualization_msgs/msg/MeshFile'](
                        filename='', data=np.array([1, 2, 3], dtype=np.uint8)),
                    mesh_use_embedded_materials=False)])))
    KV = T['diagnostic_msgs/msg/KeyValue']
    DS = T['diagnostic_msgs/msg/DiagnosticStatus']
    out.append(('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', BASE_NS + 70_000_000,
                T['diagnostic_msgs/msg/DiagnosticArray'](
                    header=header(0, ''),
                    status=[DS(level=1, name='bevheight: detector', message='slow',
                               hardware_id='gpu0',
                               values=[KV(key='processing_time_ms', value='123.4'),
                                       KV(key='calibration_generation', value='2')])])))
    out.append(('/clock', 'rosgraph_msgs/msg/Clock', BASE_NS + 80_000_000,
                T['rosgraph_msgs/msg/Clock'](clock=Time(sec=1_700_000_000, nanosec=80_000_000))))
    # A recorder writes in arrival order: keep the bag in timestamp order.
    out.sort(key=lambda m: m[2])
    return out


def write_bag(path: Path, ts, msgs, plugin, storage_zstd: bool = False, rosbag2_zstd=None) -> None:
    """`storage_zstd`: MCAP chunk compression; `rosbag2_zstd`: rosbag2's own compression mode
    (CompressionMode.FILE or .MESSAGE, zstd)."""
    writer = Writer(path, version=9, storage_plugin=plugin)
    if storage_zstd:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    if rosbag2_zstd is not None:
        writer.set_compression(rosbag2_zstd, CompressionFormat.ZSTD)
    with writer:
        conns = {}
        for topic, typ, _, _ in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=ts)
        for topic, typ, t, msg in msgs:
            writer.write(conns[topic], t, ts.serialize_cdr(msg, typ))


def rechunk(src: Path, dst: Path, compression, summary: bool) -> None:
    """Copies an MCAP file record by record into new chunks with the `mcap` package."""
    from mcap.reader import make_reader
    from mcap.writer import IndexType, Writer as McapWriter

    with src.open('rb') as f, dst.open('wb') as out:
        reader = make_reader(f)
        header = reader.get_header()
        kwargs = dict(compression=compression, chunk_size=2048)
        if not summary:
            kwargs.update(index_types=IndexType.NONE, repeat_channels=False, repeat_schemas=False,
                          use_statistics=False, use_summary_offsets=False)
        w = McapWriter(out, **kwargs)
        w.start(profile=header.profile, library='mcap-python rechunk')
        schema_ids, channel_ids = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema.id not in schema_ids:
                schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schema_ids[schema.id],
                    channel.metadata)
            w.add_message(channel_ids[channel.id], message.log_time, message.data,
                          message.publish_time, message.sequence)
        w.finish()


def cmd_write(out: Path, msg_dir: Path) -> dict:
    from mcap.writer import CompressionType

    ts = jazzy_plus_ours(msg_dir)
    msgs = build_messages(ts)
    out.mkdir(parents=True, exist_ok=True)
    write_bag(out / 'rosbags_mcap', ts, msgs, StoragePlugin.MCAP)
    write_bag(out / 'rosbags_sqlite3', ts, msgs, StoragePlugin.SQLITE3)
    write_bag(out / 'rosbags_mcap_zstd', ts, msgs, StoragePlugin.MCAP, storage_zstd=True)
    # Storage order differs from log time (a recorder's threads interleave): the messages
    # written in a fixed shuffled order, each keeping its timestamp.
    order = [(i * 7 + 3) % len(msgs) for i in range(len(msgs))]
    assert sorted(order) == list(range(len(msgs)))
    shuffled = [msgs[i] for i in order]
    write_bag(out / 'rosbags_mcap_jittered', ts, shuffled, StoragePlugin.MCAP)
    write_bag(out / 'rosbags_sqlite3_jittered', ts, shuffled, StoragePlugin.SQLITE3)
    # rosbag2 compression, as `ros2 bag record --compression-mode file|message` writes it.
    for mode in (CompressionMode.FILE, CompressionMode.MESSAGE):
        for name, plugin in (('sqlite3', StoragePlugin.SQLITE3), ('mcap', StoragePlugin.MCAP)):
            write_bag(out / f'rosbags_{name}_{mode.name.lower()}_zstd', ts, msgs, plugin,
                      rosbag2_zstd=mode)
    src = out / 'rosbags_mcap' / 'rosbags_mcap.mcap'
    rechunk(src, out / 'lz4_summary.mcap', CompressionType.LZ4, summary=True)
    rechunk(src, out / 'zstd_no_summary.mcap', CompressionType.ZSTD, summary=False)
    expected = []
    for topic, typ, t, msg in msgs:
        raw = ts.serialize_cdr(msg, typ)
        # Values as on the wire (float32 fields rounded), via rosbags' own decoder.
        expected.append({'topic': topic, 'type': typ, 'timestamp': t,
                         'msg': plain(ts.deserialize_cdr(raw, typ)), 'cdr': bytes(raw).hex()})
    (out / 'expected.json').write_text(json.dumps(expected, indent=1))
    return {'messages': len(expected)}


def cmd_digest(bag: Path) -> dict:
    from rosbags.typesys import get_typestore as gts

    result: dict = {'rosbags': [], 'topics': {}, 'mcap': None}
    with Reader(bag) as reader:
        store = gts(Stores.EMPTY)
        for conn in reader.connections:
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        for conn in reader.connections:
            result['topics'][conn.topic] = {
                'type': conn.msgtype,
                'stored_hash': conn.digest,
                'computed_hash': store.hash_rihs01(conn.msgtype),
                'count': conn.msgcount,
                'definition_format': conn.msgdef.format.name,
            }
        for conn, t, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            result['rosbags'].append({'topic': conn.topic, 'type': conn.msgtype, 'timestamp': t,
                                      'msg': plain(msg), 'cdr': bytes(raw).hex()})
        result['duration'] = reader.duration
        result['message_count'] = reader.message_count
    mcaps = sorted(bag.glob('*.mcap')) if bag.is_dir() else ([bag] if bag.suffix == '.mcap' else [])
    if mcaps:
        from mcap.reader import make_reader

        entries = []
        with mcaps[0].open('rb') as f:
            reader = make_reader(f)
            header = reader.get_header()
            summary = reader.get_summary()
            meta = [{'name': m.name, 'keys': sorted(m.metadata)} for m in reader.iter_metadata()]
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                entries.append({'topic': channel.topic, 'schema': schema.name,
                                'schema_encoding': schema.encoding,
                                'message_encoding': channel.message_encoding,
                                'log_time': message.log_time, 'cdr': message.data.hex()})
        result['mcap'] = {
            'profile': header.profile,
            'messages': entries,
            'has_summary': summary is not None,
            'chunk_indexes': len(summary.chunk_indexes) if summary else 0,
            'statistics_count': summary.statistics.message_count
            if summary and summary.statistics else None,
            'metadata': meta,
            'compressions': sorted({c.compression for c in summary.chunk_indexes})
            if summary else [],
        }
    return result


def cmd_types(msg_dir: Path) -> dict:
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    ours = get_typestore(Stores.EMPTY)
    ours.register(msg_types_from_dir(msg_dir))
    res = {}
    for name in sorted(ours.fielddefs):
        res[name] = {
            'hash': ours.hash_rihs01(name),
            'jazzy_hash': jazzy.hash_rihs01(name) if name in jazzy.fielddefs else None,
            'msgdef': ours.generate_msgdef(name, ros_version=2)[0],
        }
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest='cmd', required=True)
    w = sub.add_parser('write')
    w.add_argument('out', type=Path)
    w.add_argument('--msg-dir', type=Path, required=True)
    d = sub.add_parser('digest')
    d.add_argument('bag', type=Path)
    t = sub.add_parser('types')
    t.add_argument('--msg-dir', type=Path, required=True)
    args = ap.parse_args()
    if args.cmd == 'write':
        res = cmd_write(args.out, args.msg_dir)
    elif args.cmd == 'digest':
        res = cmd_digest(args.bag)
    else:
        res = cmd_types(args.msg_dir)
    json.dump(res, sys.stdout)
    return 0


if __name__ == '__main__':
    sys.exit(main())
