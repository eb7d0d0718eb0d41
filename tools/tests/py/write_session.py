"""Write a small wearable session with the independent ROS 2 writer `rosbags` (rosbag2, MCAP
storage): every message type priormap reads, with known values, so the Rust reader can be
checked against them. Usage: write_session.py BAG_DIR"""
import sys

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types
Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
Vector3, Quaternion = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]


def header(k, frame):
    return Header(stamp=Time(sec=100 + k, nanosec=250_000_000), frame_id=frame)


W, H = 4, 3
with Writer(sys.argv[1], version=8, storage_plugin=StoragePlugin.MCAP) as w:
    def conn(topic, name):
        return w.add_connection(topic, name, typestore=ts)

    seg = conn("/segmentation/labels", "sensor_msgs/msg/Image")
    depth = conn("/camera/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image")
    info = conn("/camera/camera/color/camera_info", "sensor_msgs/msg/CameraInfo")
    imu = conn("/camera/camera/imu", "sensor_msgs/msg/Imu")
    gps = conn("/gps/fix", "sensor_msgs/msg/NavSatFix")
    tf = conn("/tf_static", "tf2_msgs/msg/TFMessage")
    truth = conn("/ground_truth/pose", "geometry_msgs/msg/PoseStamped")

    def put(c, k, msg):
        w.write(c, (100 + k) * 1_000_000_000 + 250_000_000, ts.serialize_cdr(msg, c.msgtype))

    put(tf, 0, T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
        header=header(0, "camera_link"), child_frame_id="camera_imu_optical_frame",
        transform=T["geometry_msgs/msg/Transform"](translation=Vector3(x=0.01, y=0.02, z=0.03),
                                                    rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)))]))
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    put(info, 0, T["sensor_msgs/msg/CameraInfo"](
        header=header(0, "camera_color_optical_frame"), height=H, width=W, distortion_model="plumb_bob",
        d=np.array([0.1, -0.2, 0.0, 0.0, 0.01]), k=np.array([3.0, 0, 2.0, 0, 3.0, 1.5, 0, 0, 1.0]),
        r=np.eye(3).flatten(), p=np.array([3.0, 0, 2.0, 0, 0, 3.0, 1.5, 0, 0, 0, 1.0, 0]),
        binning_x=0, binning_y=0, roi=roi))
    for k in range(3):
        labels = (np.arange(W * H, dtype=np.uint8) + k) % 4
        put(seg, k, T["sensor_msgs/msg/Image"](header=header(k, "camera_color_optical_frame"), height=H, width=W,
                                               encoding="mono8", is_bigendian=0, step=W, data=labels))
        mm = (np.arange(W * H, dtype=np.uint16) * 100 + 1000 * k).astype("<u2")
        put(depth, k, T["sensor_msgs/msg/Image"](header=header(k, "camera_color_optical_frame"), height=H, width=W,
                                                 encoding="16UC1", is_bigendian=0, step=2 * W, data=mm.view(np.uint8)))
        put(imu, k, T["sensor_msgs/msg/Imu"](
            header=header(k, "camera_imu_optical_frame"), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=np.array([-1.0] + [0.0] * 8), angular_velocity=Vector3(x=0.1 * k, y=0.2, z=0.3),
            angular_velocity_covariance=np.eye(3).flatten() * 1e-4,
            linear_acceleration=Vector3(x=0.0, y=0.1, z=9.81), linear_acceleration_covariance=np.eye(3).flatten() * 1e-2))
        put(gps, k, T["sensor_msgs/msg/NavSatFix"](
            header=header(k, "gps"), status=T["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
            latitude=40.44 + 1e-5 * k, longitude=-79.94, altitude=250.0,
            position_covariance=np.eye(3).flatten() * 4.0, position_covariance_type=2))
        put(truth, k, T["geometry_msgs/msg/PoseStamped"](
            header=header(k, "map"), pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=1.0 * k, y=2.0, z=1.5),
                orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))))
