"""rosbag2 bags of suite runs, written and read with ``rosbags`` (no rclpy).

- :func:`suite_typestore`: Jazzy's standard types plus ctamd_interfaces,
  registered from the installed ``.msg`` files, so a bag stores the full
  definitions of our custom types and any rosbag2 reader can decode them.
- :class:`BagWriter`: an MCAP bag with metadata version 8 (what Jazzy's
  ``ros2 bag`` reads), flushed chunk by chunk so a crash loses at most the
  last flush interval.
- :func:`reindex`: a bag cut short by a crash has no MCAP summary/footer and
  no metadata.yaml; this streams the complete records (``mcap``'s
  StreamReader stops at the torn tail) into a new, valid bag, like
  ``ros2 bag reindex``.
"""
from __future__ import annotations

import argparse
import shutil
import struct
import sys
import time
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

JAZZY_BAG_VERSION = 8
MODEL_KEY = 'ctamd/model_yaml'   # custom_data key holding the run's model YAML
INTERFACES = 'ctamd_interfaces'


def interface_msg_dir() -> Path:
    """The installed ctamd_interfaces/msg folder (share/ of the package)."""
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory(INTERFACES)) / 'msg'


def suite_typestore(msg_dir: Path | None = None):
    store = get_typestore(Stores.ROS2_JAZZY)
    msg_dir = msg_dir or interface_msg_dir()
    types = {}
    for f in sorted(msg_dir.glob('*.msg')):
        types.update(get_types_from_msg(f.read_text(), f'{INTERFACES}/msg/{f.stem}'))
    store.register(types)
    return store


class BagWriter:
    """Append serialized (CDR) messages per topic; close() writes the index and metadata."""

    def __init__(self, path: str | Path, typestore, *, flush_interval: float = 1.0):
        self.path = Path(path)
        self.typestore = typestore
        self.writer = Writer(self.path, version=JAZZY_BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections = {}
        self.counts = {}
        self.flush_interval = flush_interval
        self._last_flush = time.monotonic()

    def add_topic(self, topic: str, msgtype: str, qos_profiles=()):
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(
                topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(qos_profiles))
            self.counts[topic] = 0
        return self.connections[topic]

    def write(self, topic: str, timestamp_ns: int, data: bytes):
        self.writer.write(self.connections[topic], int(timestamp_ns), data)
        self.counts[topic] += 1
        if time.monotonic() - self._last_flush > self.flush_interval:
            self.flush()

    def flush(self):
        """Put everything written so far on disk as complete MCAP chunks."""
        storage = self.writer.storage
        if storage is not None and storage.chunk.bio.tell():
            storage.close_chunk()  # rosbags otherwise holds up to 1 MiB in memory
            storage.bio.flush()
        self._last_flush = time.monotonic()

    def close(self):
        if self.writer.storage is not None:
            self.writer.close()


def open_reader(path: str | Path):
    """An AnyReader on a bag; the definitions come from the bag itself."""
    from rosbags.highlevel import AnyReader
    return AnyReader([Path(path)])


def reindex(path: str | Path, out: str | Path | None = None) -> dict:
    """Recover a bag whose recorder died: returns per-topic message counts.

    Reads every complete record of the MCAP file(s) in ``path`` and writes a
    valid bag to ``out`` (default: in place, keeping the torn file as
    ``*.mcap.torn``).
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    files = sorted(path.glob('*.mcap')) if path.is_dir() else [path]
    if not files:
        raise FileNotFoundError(f'no .mcap file in {path}')
    schemas, channels, messages = {}, {}, []
    for f in files:
        with open(f, 'rb') as fh:
            try:
                for rec in StreamReader(fh).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        messages.append((rec.channel_id, rec.log_time, rec.data))
            except (McapError, EOFError, struct.error):
                pass  # the torn tail: everything before it is kept
    dest = Path(out) if out else path.with_name(path.name + '.reindex')
    if dest.exists():
        shutil.rmtree(dest)
    store = get_typestore(Stores.ROS2_JAZZY)
    writer = Writer(dest, version=JAZZY_BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conns, counts = {}, {}
    for cid, ch in channels.items():
        sc = schemas[ch.schema_id]
        msgdef = sc.data.decode()
        register_definition(store, sc.name, msgdef)
        conns[cid] = writer.add_connection(ch.topic, sc.name, msgdef=msgdef, rihs01=store.hash_rihs01(sc.name))
        counts[ch.topic] = 0
    for cid, ts, data in messages:
        writer.write(conns[cid], ts, data)
        counts[channels[cid].topic] += 1
    writer.close()
    if out is None:
        for f in files:
            f.rename(f.with_name(f.name + '.torn'))
        (path / 'metadata.yaml').unlink(missing_ok=True)
        for f in dest.iterdir():
            f.rename(path / f.name)
        dest.rmdir()
    return counts


def register_definition(store, msgtype: str, msgdef: str):
    """Register a bag-stored ros2msg definition (the type, then its
    dependencies after '=' lines and 'MSG: pkg/Name' headers)."""
    parts = msgdef.split('=' * 80 + '\n')
    types = dict(get_types_from_msg(parts[0], msgtype))
    for part in parts[1:]:
        head, _, body = part.partition('\n')
        pkg, _, name = head.removeprefix('MSG: ').strip().rpartition('/')
        types.update(get_types_from_msg(body, f'{pkg.split("/")[0]}/msg/{name}'))
    store.register({k: v for k, v in types.items() if k not in store.fielddefs})


def reindex_main(argv=None):
    ap = argparse.ArgumentParser(description='Recover a rosbag2 MCAP bag cut short by a crash.')
    ap.add_argument('bag', help='bag folder (or .mcap file)')
    ap.add_argument('--out', help='write the recovered bag here instead of in place')
    a = ap.parse_args(argv)
    try:
        counts = reindex(a.bag, a.out)
    except (FileNotFoundError, OSError) as e:
        print(f'bag_reindex: {e}', file=sys.stderr)
        return 2
    for topic, n in sorted(counts.items()):
        print(f'{n:10d}  {topic}')
    print(f'recovered {sum(counts.values())} messages into {a.out or a.bag}')
    return 0
