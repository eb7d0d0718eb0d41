"""Re-write a session with the independent ROS 2 writer `rosbags` (rosbag2, MCAP storage):
every message is decoded by rosbags' own CDR deserializer and serialized again by it, so the
bytes priormap then reads are rosbags', not priormap's. Usage: rewrite_session.py IN.mcap BAG_DIR"""
import sys

from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

ts = get_typestore(Stores.ROS2_HUMBLE)
with open(sys.argv[1], "rb") as f, Writer(sys.argv[2], version=8, storage_plugin=StoragePlugin.MCAP) as w:
    conns = {}
    for schema, channel, message in make_reader(f).iter_messages():
        if channel.topic not in conns:
            conns[channel.topic] = w.add_connection(channel.topic, schema.name, typestore=ts)
        msg = ts.deserialize_cdr(message.data, schema.name)
        w.write(conns[channel.topic], message.log_time, ts.serialize_cdr(msg, schema.name))
