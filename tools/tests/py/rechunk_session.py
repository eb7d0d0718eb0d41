"""Re-write an MCAP file with the independent `mcap` Python writer, every chunk compressed with
the given codec (lz4 or zstd), small chunks so there are many. Usage: rechunk_session.py IN OUT CODEC"""
import sys

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

codec = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}[sys.argv[3]]
with open(sys.argv[1], "rb") as f, open(sys.argv[2], "wb") as out:
    w = Writer(out, compression=codec, chunk_size=256 * 1024)
    w.start(profile="ros2", library="rechunk_session.py")
    schemas, channels = {}, {}
    for schema, channel, message in make_reader(f).iter_messages():
        if schema.id not in schemas:
            schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
        if channel.id not in channels:
            channels[channel.id] = w.register_channel(
                channel.topic, channel.message_encoding, schemas[schema.id], channel.metadata
            )
        w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time, message.sequence)
    w.finish()
