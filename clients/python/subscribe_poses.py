"""Example: print layoutd's aligned poses and layouts as they come.

    pip install ./clients/python
    python3 clients/python/subscribe_poses.py [LAYOUTD_TOML]

The root and the iceoryx2 config come from the layoutd.toml (the argument,
else $LAYOUTD_CONFIG, else /etc/layoutd/layoutd.toml), as for layoutctl.
Run it as the user that runs layoutd (iceoryx2 grants access to the owner
only). Ctrl-C ends it.
"""

import sys

import layoutd

with layoutd.connect(sys.argv[1] if len(sys.argv) > 1 else None, timeout=30) as ld:
    print(ld)
    poses, layouts = ld.poses(), ld.layouts()
    try:
        for pose in poses:
            x, y, theta = pose.lidar_pose
            print(f"pose kf={pose.keyframe_id} x={x:.3f} y={y:.3f} theta={theta:.3f} {pose.alignment_state}")
            while (lay := layouts.try_receive()) is not None:
                print(f"layout kf={lay.keyframe_id} walls={len(lay.walls)} corners={len(lay.corners)}")
    except KeyboardInterrupt:
        pass
