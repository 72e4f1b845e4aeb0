"""rosbag2 bags without rosbag2: the public reading/writing API of this package.

    from grasp_fce_robot_sim.bags.bag_io import BagWriter, open_bag, BagError

    with BagWriter("out/scenes", storage="mcap") as bag:
        bag.add_topic("/stereo/left/image_raw", "sensor_msgs/msg/Image", qos="sensor_data")
        bag.write("/stereo/left/image_raw", stamp_ns, serialize_message(image))

    with open_bag("out/scenes") as bag:
        for topic, msgtype, stamp_ns, data in bag.messages():
            ...

Pure Python (rosbags + PyYAML), no rclpy: the node layer turns the CDR bytes
into messages with rclpy.serialization. See docs/bags.md.
"""

from grasp_fce_robot_sim.bags.bag_errors import BagError
from grasp_fce_robot_sim.bags.bag_qos import QOS_PRESETS, QosProfile
from grasp_fce_robot_sim.bags.bag_reader import BagMessage, BagReader, BagTopic, open_bag
from grasp_fce_robot_sim.bags.bag_writer import BagWriter

__all__ = [
    "QOS_PRESETS",
    "BagError",
    "BagMessage",
    "BagReader",
    "BagTopic",
    "BagWriter",
    "QosProfile",
    "open_bag",
]
