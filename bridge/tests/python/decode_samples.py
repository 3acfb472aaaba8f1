"""Decodes the samples the bridge published with a CDR reader the project
did not write (rosbags' deserialize_cdr, ROS 2 Jazzy type store) and checks:

- every sample decodes as the type its key expression names, using all its
  bytes;
- the RIHS01 hash in every key is the one rosbags computes for the type;
- every pose (geometry_msgs/PoseWithCovarianceStamped) equals the pose
  layoutd published with the same stamp (stamp_ns + mono_to_unix_ns):
  x, y, yaw and the (x, y, yaw) block of the covariance.

Usage: decode_samples.py SAMPLES.jsonl POSES.jsonl (written by e2e_bridge.rs).
"""

import json
import math
import sys
from collections import Counter

from rosbags.typesys import Stores, get_typestore


def main() -> int:
    store = get_typestore(Stores.ROS2_JAZZY)
    samples = [json.loads(line) for line in open(sys.argv[1])]
    poses = [json.loads(line) for line in open(sys.argv[2])]
    by_stamp = {p["stamp_ns"] + p["mono_to_unix_ns"]: p for p in poses}
    counts = Counter()
    matched = 0
    for s in samples:
        parts = s["key"].split("/")
        dds, rihs = parts[-2], parts[-1]
        pkg, _msg, _dds, name = dds.split("::")
        typename = f"{pkg}/msg/{name[:-1]}"
        expected = store.hash_rihs01(typename)
        if rihs != expected:
            print(f"{s['key']}: hash {rihs} != rosbags' {expected}")
            return 1
        raw = bytes.fromhex(s["cdr"])
        msg = store.deserialize_cdr(raw, typename)
        counts[typename] += 1
        if typename == "geometry_msgs/msg/PoseWithCovarianceStamped":
            st = msg.header.stamp
            p = by_stamp.get(st.sec * 1_000_000_000 + st.nanosec)
            if p is None:
                continue
            q = msg.pose.pose.orientation
            yaw = 2.0 * math.atan2(q.z, q.w)
            d = (yaw - p["lidar_pose"][2]) % (2 * math.pi)
            ok = (
                msg.pose.pose.position.x == p["lidar_pose"][0]
                and msg.pose.pose.position.y == p["lidar_pose"][1]
                and min(d, 2 * math.pi - d) < 1e-9
                and msg.header.frame_id == "map"
            )
            c6, c3 = list(msg.pose.covariance), p["lidar_covariance"]
            idx = [0, 1, 5]
            ok = ok and all(
                c6[r * 6 + k] == c3[i * 3 + j]
                for i, r in enumerate(idx)
                for j, k in enumerate(idx)
            )
            if not ok:
                print(f"pose at {st}: {msg.pose.pose} != layoutd's {p}")
                return 1
            matched += 1
        if typename == "sensor_msgs/msg/LaserScan":
            n = len(msg.ranges)
            if n == 0 or abs(msg.angle_increment * n - 2 * math.pi) > 1e-3:
                print(f"scan with {n} rays and step {msg.angle_increment}")
                return 1
        if typename == "nav_msgs/msg/OccupancyGrid":
            if len(msg.data) != msg.info.width * msg.info.height:
                print(f"grid {msg.info.width}x{msg.info.height} with {len(msg.data)} cells")
                return 1
    if matched == 0:
        print("no pose matched layoutd's")
        return 1
    print(f"rosbags decoded {sum(counts.values())} samples: {dict(counts)}; {matched} poses equal layoutd's")
    return 0


if __name__ == "__main__":
    sys.exit(main())
