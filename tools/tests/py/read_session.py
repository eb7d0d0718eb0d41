"""Read a priormap session with the independent ROS 2 MCAP reader (mcap-ros2-support) and
print, as JSON, the messages per topic and type, plus a few decoded fields."""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

counts = {}
first = {}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    header = reader.get_header()
    for schema, channel, message, ros in reader.iter_decoded_messages():
        key = f"{channel.topic} {schema.name}"
        counts[key] = counts.get(key, 0) + 1
        if channel.topic not in first:
            if schema.name == "sensor_msgs/msg/Image":
                first[channel.topic] = {"encoding": ros.encoding, "width": ros.width, "height": ros.height, "bytes": len(ros.data)}
            elif schema.name == "sensor_msgs/msg/NavSatFix":
                first[channel.topic] = {"latitude": ros.latitude, "longitude": ros.longitude}
            elif schema.name == "sensor_msgs/msg/Imu":
                first[channel.topic] = {"accel_z": ros.linear_acceleration.z}
            elif schema.name == "tf2_msgs/msg/TFMessage":
                first[channel.topic] = {"child": ros.transforms[0].child_frame_id}
print(json.dumps({"profile": header.profile, "counts": counts, "first": first}))
